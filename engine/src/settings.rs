//! Render settings: one struct, each default with its reason.

use crate::error::{Error, Result};

/// Which tracer finds the intersections.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Tracer {
    /// BVH ray tracing with exact intersections: the ground truth.
    Reference,
    /// Image-space tracing against layered images (the paper's method).
    Layered,
}

impl std::str::FromStr for Tracer {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "reference" => Ok(Tracer::Reference),
            "layered" => Ok(Tracer::Layered),
            _ => Err(Error::Settings(format!("unknown tracer {s:?}: expected \"reference\" or \"layered\""))),
        }
    }
}

/// Where inside its pixel each lens sample's image point lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFilter {
    /// Uniformly jittered over the pixel (stratified): a box filter, as Mitsuba's `box` rfilter.
    Box,
    /// Always the pixel centre: for analytic tests that compare with point samples.
    Center,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RenderSettings {
    pub width: u32,
    pub height: u32,
    /// Lens samples per pixel. The paper's 100: enough that the bokeh of 800x600 frames is smooth.
    pub lens_samples: u32,
    pub tracer: Tracer,
    /// Seed of the counter-based sampler; the same seed gives the same image, bit for bit.
    pub seed: u32,
    /// Box, to match Mitsuba and to anti-alias; Center for analytic point-sampled checks.
    pub pixel_filter: PixelFilter,
    /// Render every mirror and refractor as diffuse (its base colour kept).
    pub all_diffuse: bool,
    /// Upper bound on the lens rays one submission traces: keeps every dispatch well under a
    /// second on lavapipe (2 cores) so that no single submission trips a driver watchdog, and
    /// gives the progress callback something to report.
    pub rays_per_submission: u64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            width: 800,
            height: 600,
            lens_samples: 100,
            tracer: Tracer::Reference,
            seed: 0,
            pixel_filter: PixelFilter::Box,
            all_diffuse: false,
            rays_per_submission: 1 << 20,
        }
    }
}

/// Largest image side the engine accepts: larger frames exceed what the buffers are sized for.
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// The sampler's strata are indexed in 32 bits; beyond this the progress of one pixel is too slow anyway.
pub const MAX_LENS_SAMPLES: u32 = 1 << 16;

impl RenderSettings {
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > MAX_IMAGE_SIDE || self.height > MAX_IMAGE_SIDE {
            return Err(Error::Settings(format!(
                "image size {}x{} must be between 1x1 and {MAX_IMAGE_SIDE}x{MAX_IMAGE_SIDE}",
                self.width, self.height
            )));
        }
        if self.lens_samples == 0 || self.lens_samples > MAX_LENS_SAMPLES {
            return Err(Error::Settings(format!("lens samples {} must be between 1 and {MAX_LENS_SAMPLES}", self.lens_samples)));
        }
        if self.rays_per_submission == 0 {
            return Err(Error::Settings("rays_per_submission must be positive".into()));
        }
        if self.tracer == Tracer::Layered {
            return Err(Error::Settings("the layered tracer is not built yet; use --tracer reference".into()));
        }
        Ok(())
    }
}
