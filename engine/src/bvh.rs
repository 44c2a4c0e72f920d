//! SAH BVH, built on the host (placeholder until written).
