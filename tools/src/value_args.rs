//! The values of the command line's enumerated options (`--tracer`, `--glass`, `--hit-test`,
//! `--culls`, `--depth-bounds`, `--fresnel-reflections`), parsed by clap, each with its engine
//! setting; shared by `dofray render` and `dofray view`.

use dofray_engine::primary::DepthBounds;
use dofray_engine::{FresnelReflections, Glass, HitTest, Tracer};

/// `--tracer`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum TracerArg {
    /// The BVH ray tracer: the ground truth.
    Reference,
    /// Lens rays against layered images (the image-space method).
    Layered,
}

/// `--glass`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum GlassArg {
    /// The refracted ray alone (reflected under total internal reflection).
    Refract,
    /// Both rays, weighted by the Fresnel reflectance.
    Fresnel,
}

/// `--fresnel-reflections`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum FresnelReflectionsArg {
    /// With the refracted ray's batch, against the BVH.
    Bvh,
    /// Each to its own cluster's image (the paper's rule for both rays).
    Images,
}

/// `--hit-test`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum HitTestArg {
    /// The triangle stored in the texel.
    Exact,
    /// Also the neighbouring texels' triangles.
    Neighbours,
    /// The sampled depth alone.
    Depth,
}

/// `--culls`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CullArg {
    /// Cull 1: what lies before the cluster's near plane.
    Near,
    /// Cull 2: what lies behind the cluster's own surface.
    Surface,
    /// Cull 3: triangles outside the cone of the cluster's normals.
    Cone,
    /// No cull.
    None,
}

/// `--depth-bounds`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum DepthBoundsArg {
    /// A min/max mip pyramid over each pixel's conservative depth range.
    Pyramid,
    /// Full-resolution N-buffers (with --nbuffer-levels and --nbuffer-f32).
    Nbuffers,
}

impl From<TracerArg> for Tracer {
    fn from(t: TracerArg) -> Tracer {
        match t {
            TracerArg::Reference => Tracer::Reference,
            TracerArg::Layered => Tracer::Layered,
        }
    }
}

impl From<GlassArg> for Glass {
    fn from(g: GlassArg) -> Glass {
        match g {
            GlassArg::Refract => Glass::Refract,
            GlassArg::Fresnel => Glass::Fresnel,
        }
    }
}

impl From<FresnelReflectionsArg> for FresnelReflections {
    fn from(f: FresnelReflectionsArg) -> FresnelReflections {
        match f {
            FresnelReflectionsArg::Bvh => FresnelReflections::Bvh,
            FresnelReflectionsArg::Images => FresnelReflections::Images,
        }
    }
}

impl From<HitTestArg> for HitTest {
    fn from(h: HitTestArg) -> HitTest {
        match h {
            HitTestArg::Exact => HitTest::Exact,
            HitTestArg::Neighbours => HitTest::Neighbours,
            HitTestArg::Depth => HitTest::Depth,
        }
    }
}

impl From<DepthBoundsArg> for DepthBounds {
    fn from(d: DepthBoundsArg) -> DepthBounds {
        match d {
            DepthBoundsArg::Pyramid => DepthBounds::Pyramid,
            DepthBoundsArg::Nbuffers => DepthBounds::NBuffers,
        }
    }
}
