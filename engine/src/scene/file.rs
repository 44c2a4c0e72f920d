//! Scene files (placeholder until written).
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{0}")]
    Other(String),
}
