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

/// How a lens ray decides that it meets a layer texel (glsl/primary/trace.comp).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HitTest {
    /// The texel's point-sampled depth lies within the ray's depth span over the pixel (plus
    /// `thickness`): the rule of BokehLab and McGuire-Mara.
    Depth,
    /// The ray is intersected exactly with the texel's stored triangle; the depth rule (without
    /// slack) only where that triangle is missed. Removes the staircase of sampled depth.
    Exact,
    /// As `Exact`, and the triangles of the four neighbouring texels are tested exactly too:
    /// recovers silhouettes and small triangles that the cell's own texel did not keep.
    Neighbours,
}

/// Settings of the image-space (layered) tracer, the paper's defaults where it gives them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LayeredSettings {
    /// Depth layers per pixel of the camera's layered image: the paper's (and Lee et al.'s) 4.
    pub layers: u32,
    /// Lens sectors sharing a footprint bound: 4 in the paper; 16 for very large apertures.
    pub sectors: u32,
    /// Footprint narrowing iterations: Lee et al. report about three suffice.
    pub narrowing_iterations: u32,
    /// How a ray decides that it hits a texel of the layered image: the depth rule, the texel's
    /// triangle, or its neighbours' too.
    pub hit_test: HitTest,
    /// Depth rule slack, as a fraction of the ray's depth span inside a pixel: half a pixel on
    /// either side, as McGuire and Mara's half-pixel test.
    pub thickness: f32,
    /// Store the N-buffers as two f16 (rounded outward) instead of two f32: half the memory;
    /// the bounds loosen by at most 1/1024 of the depth, too little to move the error of a
    /// frame (`dofray render --nbuffer-f32` compares the two).
    pub nbuffer_half: bool,
    /// Guard band of the camera's layered image on each side, as a fraction of the output's
    /// longer side: rays of out-of-focus pixels near the border look beyond the frame. Without
    /// one the frame's border loses much of its accuracy, and scenes of strong discontinuities
    /// (scenes/thin_posts.toml) gain from more than the default; a band g wide adds 2 g of the
    /// longer side to both sides of the layered image. The README's memory table and
    /// `dofray bench --preset memory` measure it.
    pub guard_band: f32,
    /// Occupancy-histogram subintervals per pixel for bucket peeling (collisions happen only
    /// between fragments of one subinterval); 128 bits = 16 bytes a pixel.
    pub subintervals: u32,
    /// Most N-buffer levels stored (each a full-resolution image of 4-byte texels); fewer than
    /// the image needs leave the bounds exact (tighter, even, for long thin footprints) but make
    /// a footprint wider than the top level's squares read a grid of them. 0: all the image
    /// needs (floor(log2(longer side)) + 1). The default 5 (squares up to 32 pixels) keeps the
    /// error and the frame time of all the levels in less device memory (the README's memory
    /// table; `dofray bench --preset memory` measures it).
    #[serde(default = "default_nbuffer_levels")]
    pub nbuffer_levels: u32,
    /// The depth bounds of the camera's layered image: a min/max pyramid of conservative ranges
    /// (a third of one N-buffer level's memory, against several levels), or
    /// N-buffers (`nbuffer_levels`, `nbuffer_half`), whose bounds of a footprint are tighter.
    #[serde(default = "default_camera_bounds")]
    pub depth_bounds: DepthBounds,
    /// With a pyramid, lens rays walk it hierarchically, skipping the blocks their depth span
    /// misses (Hi-Z tracing, as the secondary rays do over the cluster images); off, pixel by
    /// pixel. Same hits either way. The neighbour hit test always walks pixel by pixel.
    #[serde(default = "default_true")]
    pub hierarchical_walk: bool,
    /// With a pyramid, each of its texels keeps two ranges, the near and far sides of the
    /// widest depth gap under it (a thin post and the wall behind it), so that a lens ray whose
    /// depth span falls into the gap skips the block; off, one range a texel. Same hits either
    /// way.
    #[serde(default = "default_true")]
    pub gap_pyramid: bool,
    /// The primary trace runs each screen tile with a kernel built for what its lens rays can
    /// do (`primary/tile_classes`): without the code of specular hits and of the marking where
    /// none can meet a mirror or a refractor, pixel by pixel where their segments are short
    /// (`unit_walk_cells`), without a walk where none can meet a layer; off, every tile with
    /// the frame's one kernel. Same hits and the same image either way.
    #[serde(default = "default_true")]
    pub tile_classes: bool,
    /// With tile classes and the hierarchical walk, the screen tiles whose lens rays' segments
    /// cross at most this many pixels walk them pixel by pixel: a smaller loop than the
    /// pyramid's walk, which pays where segments are long. 0: every tile walks the pyramid.
    /// Same hits either way.
    #[serde(default = "default_unit_walk_cells")]
    pub unit_walk_cells: u32,
    /// Shading once per layer texel (Lee et al.'s shaded layers): 0 shades every lens ray's
    /// hit; n > 0 shades each diffuse texel of the camera's layers once, as the mean over n x n
    /// points of its pixel, and the lens rays that meet it take that (diffuse shading does not
    /// depend on the view). Faster, with an error measured in engine/PERFORMANCE.md (texture detail
    /// below a pixel is averaged over the texel's pixel rather than where each ray lands).
    #[serde(default)]
    pub shade_texels: u32,
}

fn default_camera_bounds() -> DepthBounds {
    DepthBounds::Pyramid
}

fn default_cluster_subintervals() -> u32 {
    64
}

fn default_ray_batch() -> u32 {
    1 << 16
}

fn default_later_image_size() -> u32 {
    256
}

fn default_image_ray_ratio() -> f32 {
    1.0
}

fn default_bounce_rays() -> u32 {
    1 << 20
}

fn default_bounces() -> u32 {
    DEFAULT_BOUNCES
}

fn default_true() -> bool {
    true
}

fn default_unit_walk_cells() -> u32 {
    8
}

fn default_nbuffer_levels() -> u32 {
    5
}

impl LayeredSettings {
    /// Whether the camera's pyramid keeps the gap split (`gap_pyramid` with the pyramid depth
    /// bounds): what its build (`LayerSettings::for_camera`) and the lens rays' pipelines
    /// (`LensVariant::camera_gap`) both follow.
    pub fn gap_split(&self) -> bool {
        self.gap_pyramid && self.depth_bounds == DepthBounds::Pyramid
    }
}

impl Default for LayeredSettings {
    fn default() -> Self {
        LayeredSettings {
            layers: 4,
            sectors: 4,
            narrowing_iterations: 3,
            hit_test: HitTest::Exact,
            thickness: 0.5,
            nbuffer_half: true,
            subintervals: 128,
            guard_band: 0.08,
            nbuffer_levels: default_nbuffer_levels(),
            depth_bounds: default_camera_bounds(),
            hierarchical_walk: true,
            gap_pyramid: true,
            tile_classes: true,
            unit_walk_cells: default_unit_walk_cells(),
            shade_texels: 0,
        }
    }
}

/// Settings of the secondary stage (reflections and refractions through clustered virtual
/// viewpoints), the paper's values as defaults.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SecondarySettings {
    /// Trace specular rays against clusters' layered images. Off: specular surfaces take the
    /// environment in their specular direction (Lee et al.'s limitation).
    pub enabled: bool,
    /// Classification: polyhedron, clusters, k-means, the virtual viewpoints' field of view.
    pub clusters: ClusterSettings,
    /// Side of each cluster's square layered image: the paper's 512.
    pub image_size: u32,
    /// Depth layers of each cluster's image: the paper's 8.
    pub layers: u32,
    /// Occupancy-histogram subintervals per pixel of each cluster's image (as
    /// `LayeredSettings::subintervals`): 64, 8 bytes a pixel (2 MiB at 512x512). A cluster's
    /// view holds few surfaces a pixel, so half the camera's subintervals keep them apart as
    /// well.
    #[serde(default = "default_cluster_subintervals")]
    pub subintervals: u32,
    /// Secondary rays walk a cluster image hierarchically over its depth pyramid, skipping the
    /// blocks their depth span misses (Hi-Z tracing); off, pixel by pixel (for the comparison
    /// of the two: they find the same hits).
    #[serde(default = "default_true")]
    pub hierarchical_walk: bool,
    /// Secondary rays a ray batch holds at most (each batch re-traces a range of a cluster's
    /// marked pixels and samples, queues the rays the cluster owns, traces them, adds them up):
    /// 67 bytes of device memory each with the list for the BVH (91 in the Fresnel mode with
    /// `FresnelReflections::Bvh`, whose list holds half a batch more), 4.2 MiB at the default
    /// (5.7); more means fewer submissions. The frame grows a cluster's batches past it into
    /// memory its peak has already held (a cluster image's build frees its buffers before the
    /// batches come), never raising the peak (`secondary::trace::grown_capacity`), unless
    /// `grow_ray_batches` is false.
    #[serde(default = "default_ray_batch")]
    pub ray_batch: u32,
    /// Whether a cluster's batches grow past `ray_batch` into memory the frame has already held
    /// (true by default: fewer dispatches, the same peak and the same image); false holds every
    /// batch to `ray_batch` rays (the tests of many small batches).
    #[serde(default = "default_true")]
    pub grow_ray_batches: bool,
    /// Footprint narrowing iterations of each secondary ray over its cluster image's pyramid
    /// before the walk (as the lens rays' tiles narrow theirs, `LayeredSettings`). 0 by default:
    /// the hierarchical walk skips the blocks narrowing would cut off, and the narrowing's reads
    /// cost more than they save.
    #[serde(default)]
    pub narrowing_iterations: u32,
    /// Paths of several bounces (`RenderSettings::bounces` above 1): rays one bounce's queue
    /// holds at most (48 bytes of device memory each; two queues live at a time, each sized to
    /// what the bounce before can send). A frame whose bounce sends more is rendered again in
    /// parts of its lens samples, each within the queue.
    #[serde(default = "default_bounce_rays")]
    pub bounce_rays: u32,
    /// Side of the cluster images of the bounces past the first: 256 by default, where their
    /// build costs a third of the first bounce's 512 for a small loss (README, "Glass").
    #[serde(default = "default_later_image_size")]
    pub later_image_size: u32,
    /// Cull 1: the near plane at the cluster point closest to the virtual viewpoint.
    pub cull_near: bool,
    /// Cull 2: per pixel, fragments closer to the viewpoint than the cluster's own surface.
    pub cull_surface: bool,
    /// Cull 3: fragments whose normal lies in the cluster's cone of ray directions (reflection
    /// clusters only: rays inside a refracting solid reach back faces). It assumes that what
    /// faces away from the rays is hidden behind what faces them, true of objects seen from
    /// outside; turn it off for mirrors inside a closed mesh (a mirror box's walls are all back
    /// faces to the rays between them).
    pub cull_normal_cone: bool,
    /// The cluster images keep their specular texels' depth ranges apart from the others' in
    /// their paired pyramids (`LayerSettings::split_specular`): a secondary ray leaving a mirror
    /// or water surface then skips the gap between that surface and what lies beyond it. Same
    /// hits either way.
    #[serde(default = "default_true")]
    pub split_specular: bool,
    /// A cluster gets its layered image only if it can send at least this many secondary rays
    /// per pixel of that image (at the first bounce its marked pixels x lens samples x rays a
    /// hit sends, against `image_size` squared; at a later one its rays, against
    /// `later_image_size` squared); the rays of the clusters below it are traced against the
    /// scene's BVH instead, together, as the reference tracer traces them. Building an
    /// image costs a pass over the scene's triangles and work per pixel whatever it serves: a
    /// cluster of fewer rays than its image has pixels costs more to image than it saves.
    /// 0: every cluster is imaged (the paper's method throughout).
    #[serde(default = "default_image_ray_ratio")]
    pub image_ray_ratio: f32,
    /// Where the reflected ray of a refractor goes in the Fresnel mode (`Glass::Fresnel`).
    #[serde(default)]
    pub fresnel_reflections: FresnelReflections,
}

/// In the Fresnel mode, where a refractor's reflected ray is traced: the refracted ray of the
/// same lens sample goes to its cluster's image either way.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FresnelReflections {
    /// With its refracted ray's batch, against the scene's BVH: the refracted ray's cluster
    /// owns both rays of the sample, so that a pixel of glass or water is re-traced once (by
    /// that cluster's batches), not once for each of its two rays' clusters, and the
    /// reflections get no cluster images (the classification sees the refracted rays alone).
    /// A refractor's reflection is its dim part (the Fresnel reflectance of water is 2% head
    /// on) and mostly sky, which the BVH's root rejects and an image walks.
    #[default]
    Bvh,
    /// Each ray to the cluster of its own direction, with the cluster images (the paper's
    /// rule, applied to both rays).
    Images,
}

impl FresnelReflections {
    /// The mode's name, as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            FresnelReflections::Bvh => "bvh",
            FresnelReflections::Images => "images",
        }
    }
}

impl std::str::FromStr for FresnelReflections {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "bvh" => Ok(FresnelReflections::Bvh),
            "images" => Ok(FresnelReflections::Images),
            _ => Err(Error::Settings(format!("Fresnel reflections \"{s}\" must be \"bvh\" or \"images\""))),
        }
    }
}

impl SecondarySettings {
    /// Whether a cluster that can send `rays` secondary rays, over an image of `image_pixels`
    /// pixels, goes without its image (`image_ray_ratio`): its rays are traced against the BVH.
    pub fn traces_without_image(&self, rays: u64, image_pixels: u64) -> bool {
        rays > 0 && (rays as f64) < f64::from(self.image_ray_ratio) * image_pixels as f64
    }
}

impl Default for SecondarySettings {
    fn default() -> Self {
        SecondarySettings {
            enabled: true,
            clusters: ClusterSettings::default(),
            image_size: 512,
            layers: 8,
            subintervals: default_cluster_subintervals(),
            hierarchical_walk: true,
            ray_batch: default_ray_batch(),
            grow_ray_batches: true,
            narrowing_iterations: 0,
            bounce_rays: default_bounce_rays(),
            later_image_size: default_later_image_size(),
            cull_near: true,
            cull_surface: true,
            cull_normal_cone: true,
            split_specular: true,
            image_ray_ratio: default_image_ray_ratio(),
            fresnel_reflections: FresnelReflections::default(),
        }
    }
}

/// What a refractor (glass, water) sends at a hit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Glass {
    /// The paper's rule: the refracted ray alone (the reflected one under total internal
    /// reflection).
    #[default]
    Refract,
    /// Beyond the paper: both rays, the reflected one weighted by the Fresnel reflectance of
    /// unpolarized light and the refracted one by the rest. Two secondary rays per glass hit.
    Fresnel,
}

impl Glass {
    /// The mode's name, as the command line and the reports spell it.
    pub fn name(self) -> &'static str {
        match self {
            Glass::Refract => "refract",
            Glass::Fresnel => "fresnel",
        }
    }
}

impl std::str::FromStr for Glass {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "refract" => Ok(Glass::Refract),
            "fresnel" => Ok(Glass::Fresnel),
            _ => Err(Error::Settings(format!("glass mode \"{s}\" must be \"refract\" or \"fresnel\""))),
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

/// Everything one frame is rendered with: the image, the lens samples, the tracer and the
/// tracer's settings. `Default`: 800x600, 100 lens samples, the reference tracer.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RenderSettings {
    /// Width of the image, pixels (1 to `MAX_IMAGE_SIDE`).
    pub width: u32,
    /// Height of the image, pixels (1 to `MAX_IMAGE_SIDE`).
    pub height: u32,
    /// Lens samples per pixel. The paper's 100: enough that the bokeh of 800x600 frames is smooth.
    pub lens_samples: u32,
    /// Which tracer renders the frame: the reference BVH tracer or the layered (image-space) one.
    pub tracer: Tracer,
    /// Seed of the counter-based sampler; the same seed gives the same image, bit for bit.
    pub seed: u32,
    /// Box, to match Mitsuba and to anti-alias; Center for analytic point-sampled checks.
    pub pixel_filter: PixelFilter,
    /// Render every mirror and refractor as diffuse (its base colour kept).
    pub all_diffuse: bool,
    /// Refractors: the refracted ray alone (the paper) or Fresnel-weighted reflection and
    /// refraction; both tracers follow it.
    #[serde(default)]
    pub glass: Glass,
    /// The specular interactions (reflections, refractions, thin-walled pass-throughs) a path
    /// may take, 1 to `MAX_BOUNCES`, in both tracers. After the last one a specular surface
    /// shows the environment in its reflected direction: 1 is the one-bounce rule of the paper.
    /// The layered tracer clusters and traces each later bounce's rays as it does the first's
    /// (engine/src/secondary/bounces.rs), each bounce only where rays are left. The default,
    /// `DEFAULT_BOUNCES`, is where the bundled glass scenes stop changing (README,
    /// "Glass": the PSNR between N and N + 1 bounces).
    #[serde(default = "default_bounces")]
    pub bounces: u32,
    /// Upper bound on the lens rays one submission traces: keeps every dispatch well under a
    /// second on lavapipe (2 cores) so that no single submission trips a driver watchdog, and
    /// gives the progress callback something to report.
    pub rays_per_submission: u64,
    /// The layered tracer's primary stage (ignored by the reference tracer).
    pub layered: LayeredSettings,
    /// The layered tracer's secondary stage (ignored by the reference tracer).
    pub secondary: SecondarySettings,
    /// Progressive rendering (`dofray view`): trace only lens samples [begin, end) of the
    /// `lens_samples` (the sampler's strata stay those of all `lens_samples`), adding them to the
    /// sums the engine kept from the call that ended at `begin` (`begin` 0: from zero). A range
    /// ending before `lens_samples` returns the per-pixel sums (not divided); the one ending at
    /// `lens_samples` returns the mean, the same bits as one call without a range. `None`: all
    /// samples at once, as before. Not part of a saved configuration.
    #[serde(skip)]
    pub lens_sample_range: Option<(u32, u32)>,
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
            glass: Glass::Refract,
            bounces: DEFAULT_BOUNCES,
            rays_per_submission: 1 << 20,
            layered: LayeredSettings::default(),
            secondary: SecondarySettings::default(),
            lens_sample_range: None,
        }
    }
}

/// Most specular interactions a path may take (`RenderSettings::bounces`).
pub const MAX_BOUNCES: u32 = 64;
/// `RenderSettings::bounces` by default: the bundled glass scenes converge by then (README).
pub const DEFAULT_BOUNCES: u32 = 16;

/// Largest image side the engine accepts: larger frames exceed what the buffers are sized for.
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// The sampler's strata are indexed in 32 bits; beyond this the progress of one pixel is too slow anyway.
pub const MAX_LENS_SAMPLES: u32 = 1 << 16;

impl RenderSettings {
    /// Whether the layered tracer sends a refractor's reflected ray with its refracted one, to
    /// the BVH (the Fresnel mode with `FresnelReflections::Bvh` and the secondary stage on).
    pub fn fresnel_paired(&self) -> bool {
        self.tracer == Tracer::Layered && self.glass == Glass::Fresnel && self.secondary.enabled && self.secondary.fresnel_reflections == FresnelReflections::Bvh
    }

    /// Checks every value against its range; `Error::Settings` names the first out of it.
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
        if let Some((b, e)) = self.lens_sample_range {
            if !(b < e && e <= self.lens_samples) {
                return Err(Error::Settings(format!("lens sample range [{b}, {e}) must be non-empty and within the {} lens samples", self.lens_samples)));
            }
        }
        if !(1..=MAX_BOUNCES).contains(&self.bounces) {
            return Err(Error::Settings(format!("bounces {} must be between 1 and {MAX_BOUNCES}", self.bounces)));
        }
        if self.rays_per_submission == 0 {
            return Err(Error::Settings("rays_per_submission must be positive".into()));
        }
        let l = &self.layered;
        if !(1..=16).contains(&l.layers) {
            return Err(Error::Settings(format!("layers {} must be between 1 and 16", l.layers)));
        }
        if ![1, 4, 16].contains(&l.sectors) {
            return Err(Error::Settings(format!("lens sectors {} must be 1, 4 or 16", l.sectors)));
        }
        // The batch's trace is one dispatch of 64-wide workgroups: within 65535 of them.
        if !(2..=1 << 21).contains(&self.secondary.ray_batch) {
            return Err(Error::Settings(format!("ray batch {} must be between 2 and {}", self.secondary.ray_batch, 1 << 21)));
        }
        if !(1024..=1 << 24).contains(&self.secondary.bounce_rays) {
            return Err(Error::Settings(format!("bounce rays {} must be between 1024 and {}", self.secondary.bounce_rays, 1 << 24)));
        }
        if l.shade_texels > 8 {
            return Err(Error::Settings(format!("texel shading points {} a side must be at most 8 (0: off)", l.shade_texels)));
        }
        if l.unit_walk_cells > 1 << 16 {
            return Err(Error::Settings(format!("unit walk cells {} must be at most {}", l.unit_walk_cells, 1 << 16)));
        }
        if l.nbuffer_levels > 16 {
            return Err(Error::Settings(format!("N-buffer levels {} must be at most 16 (0: all)", l.nbuffer_levels)));
        }
        if l.narrowing_iterations > 16 {
            return Err(Error::Settings(format!("narrowing iterations {} must be at most 16", l.narrowing_iterations)));
        }
        let sec = &self.secondary;
        if sec.narrowing_iterations > 16 {
            return Err(Error::Settings(format!("secondary narrowing iterations {} must be at most 16", sec.narrowing_iterations)));
        }
        if !(16..=4096).contains(&sec.image_size) {
            return Err(Error::Settings(format!("cluster image size {} must be between 16 and 4096", sec.image_size)));
        }
        if !(sec.image_ray_ratio >= 0.0 && sec.image_ray_ratio <= 1e6) {
            return Err(Error::Settings(format!("image ray ratio {} must be between 0 and 1e6", sec.image_ray_ratio)));
        }
        if !(16..=4096).contains(&sec.later_image_size) {
            return Err(Error::Settings(format!("later bounces' cluster image size {} must be between 16 and 4096", sec.later_image_size)));
        }
        if !(1..=16).contains(&sec.layers) {
            return Err(Error::Settings(format!("cluster layers {} must be between 1 and 16", sec.layers)));
        }
        if !(l.guard_band.is_finite() && (0.0..=1.0).contains(&l.guard_band)) {
            return Err(Error::Settings(format!("guard band {} must lie in [0, 1]", l.guard_band)));
        }
        if !(l.thickness.is_finite() && l.thickness >= 0.0) {
            return Err(Error::Settings(format!("thickness {} must be finite and non-negative", l.thickness)));
        }
        Ok(())
    }
}


// --- The stages' own settings, here so that no stage and this file import from each other ----

/// Which depth bounds a layered image keeps (`LayerSettings::depth_bounds`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthBounds {
    /// Full-resolution N-buffer levels over the layer texels' depths (`nbuffer`).
    #[default]
    NBuffers,
    /// A min/max pyramid over each pixel's conservative depth range (`pyramid`).
    Pyramid,
}

impl std::str::FromStr for DepthBounds {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "pyramid" => Ok(DepthBounds::Pyramid),
            "nbuffers" => Ok(DepthBounds::NBuffers),
            _ => Err(Error::Settings(format!("depth bounds \"{s}\" must be \"pyramid\" or \"nbuffers\""))),
        }
    }
}

/// Clusters a table holds at most (`MAX_CLUSTERS` in glsl/common/clusters.glsl).
pub const MAX_CLUSTERS: u32 = 64;

/// How specular directions are binned before k-means on position.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Polyhedron {
    /// The 12 faces of the regular dodecahedron: the paper's choice (Table 1).
    #[default]
    Dodecahedron,
    /// The 6 faces of the cube: the paper's Table 1 comparison.
    Hexahedron,
    /// No binning: one k-means over position and direction (the paper's Fig. 2 comparison).
    None,
}

impl std::str::FromStr for Polyhedron {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "dodecahedron" | "12" => Ok(Polyhedron::Dodecahedron),
            "hexahedron" | "cube" | "6" => Ok(Polyhedron::Hexahedron),
            "none" | "kmeans" => Ok(Polyhedron::None),
            _ => Err(Error::Settings(format!("unknown polyhedron {s:?}: expected \"dodecahedron\", \"hexahedron\" or \"none\""))),
        }
    }
}

/// How the specular pixels are classified and the virtual viewpoints placed. Defaults are the
/// paper's where it gives them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClusterSettings {
    /// Binning of the specular directions: the dodecahedron, the paper's best (Table 1).
    pub polyhedron: Polyhedron,
    /// Target clusters in all, T: 20, the paper's best trade-off (Table 1, 12/20). A face with n
    /// of N pixels gets clamp(round(n T / N), 1, max_per_face) clusters; POLY_NONE gets T.
    pub target_clusters: u32,
    /// Most k-means clusters a face: the paper's 1 to 3.
    pub max_per_face: u32,
    /// Lloyd iterations at most (fewer when an assignment changes nothing): 8 settle the
    /// separable sets of a frame; each is two passes over the specular pixels.
    pub iterations: u32,
    /// Field of view of the virtual viewpoints' square frustum: the paper's 80 degrees.
    pub fov_degrees: f32,
    /// POLY_NONE only: weight of |d - d_c|^2 against |p - c|^2 / scene_scale^2, where
    /// scene_scale is the diagonal of the specular pixels' bounds: 1, equal footing.
    pub dir_weight: f32,
    /// Keep the specular pixel records (`Classification::pixels`) for inspection; off in a frame
    /// (they are only needed while classifying).
    pub keep_pixels: bool,
}

impl Default for ClusterSettings {
    fn default() -> Self {
        ClusterSettings {
            polyhedron: Polyhedron::Dodecahedron,
            target_clusters: 20,
            max_per_face: 3,
            iterations: 8,
            fov_degrees: 80.0,
            dir_weight: 1.0,
            keep_pixels: false,
        }
    }
}

impl ClusterSettings {
    /// Checks every value against its range; `Error::Settings` names the first out of it.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Settings(format!("cluster settings: {m}")));
        if self.target_clusters == 0 || self.target_clusters > MAX_CLUSTERS {
            return bad(format!("target clusters {} must be between 1 and {MAX_CLUSTERS}", self.target_clusters));
        }
        if self.max_per_face == 0 || self.max_per_face * 12 > MAX_CLUSTERS {
            return bad(format!("clusters a face {} must be between 1 and {}", self.max_per_face, MAX_CLUSTERS / 12));
        }
        if self.iterations > 64 {
            return bad(format!("k-means iterations {} must be at most 64", self.iterations));
        }
        if !(self.fov_degrees.is_finite() && self.fov_degrees > 1.0 && self.fov_degrees < 170.0) {
            return bad(format!("virtual viewpoint field of view {} degrees must lie in (1, 170)", self.fov_degrees));
        }
        if !(self.dir_weight.is_finite() && self.dir_weight >= 0.0) {
            return bad(format!("direction weight {} must be finite and non-negative", self.dir_weight));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glass_modes_parse_and_round_trip() {
        for g in [Glass::Refract, Glass::Fresnel] {
            assert_eq!(g.name().parse::<Glass>().unwrap(), g);
            assert_eq!(serde_json::to_string(&g).unwrap(), format!("\"{}\"", g.name()));
        }
        let e = "Fresnel".parse::<Glass>().unwrap_err();
        assert!(matches!(&e, Error::Settings(m) if m.contains("\"refract\" or \"fresnel\"")), "{e}");
        // Settings written before the mode existed read as the paper's rule.
        let mut v = serde_json::to_value(RenderSettings::default()).unwrap();
        v.as_object_mut().unwrap().remove("glass");
        assert_eq!(serde_json::from_value::<RenderSettings>(v).unwrap().glass, Glass::Refract);
    }

    #[test]
    fn fresnel_reflection_modes_parse_and_default_to_the_bvh() {
        for f in [FresnelReflections::Bvh, FresnelReflections::Images] {
            assert_eq!(f.name().parse::<FresnelReflections>().unwrap(), f);
            assert_eq!(serde_json::to_string(&f).unwrap(), format!("\"{}\"", f.name()));
        }
        let e = "image".parse::<FresnelReflections>().unwrap_err();
        assert!(matches!(&e, Error::Settings(m) if m.contains("\"bvh\" or \"images\"")), "{e}");
        let mut v = serde_json::to_value(SecondarySettings::default()).unwrap();
        v.as_object_mut().unwrap().remove("fresnel_reflections");
        assert_eq!(serde_json::from_value::<SecondarySettings>(v).unwrap().fresnel_reflections, FresnelReflections::Bvh);
        // Paired only where it applies: the layered tracer's Fresnel mode with its secondary stage.
        let mut s = RenderSettings { tracer: Tracer::Layered, glass: Glass::Fresnel, ..RenderSettings::default() };
        assert!(s.fresnel_paired());
        s.secondary.fresnel_reflections = FresnelReflections::Images;
        assert!(!s.fresnel_paired());
        s.secondary.fresnel_reflections = FresnelReflections::Bvh;
        for off in [RenderSettings { glass: Glass::Refract, ..s.clone() }, RenderSettings { tracer: Tracer::Reference, ..s.clone() }, RenderSettings { secondary: SecondarySettings { enabled: false, ..s.secondary.clone() }, ..s.clone() }] {
            assert!(!off.fresnel_paired(), "{:?} {:?} {}", off.tracer, off.glass, off.secondary.enabled);
        }
    }

    #[test]
    fn bounces_are_checked_and_default_when_missing() {
        let mut s = RenderSettings::default();
        for (b, ok) in [(0, false), (1, true), (MAX_BOUNCES, true), (MAX_BOUNCES + 1, false)] {
            s.bounces = b;
            assert_eq!(s.validate().is_ok(), ok, "{b}");
        }
        let mut v = serde_json::to_value(RenderSettings::default()).unwrap();
        v.as_object_mut().unwrap().remove("bounces");
        assert_eq!(serde_json::from_value::<RenderSettings>(v).unwrap().bounces, DEFAULT_BOUNCES);
    }

    #[test]
    fn nbuffer_level_caps_are_checked() {
        let mut s = RenderSettings::default();
        s.layered.nbuffer_levels = 17;
        assert!(matches!(s.validate(), Err(Error::Settings(_))));
        s.layered.nbuffer_levels = 16;
        assert!(s.validate().is_ok());
    }

    #[test]
    fn image_ray_ratios_are_checked() {
        let mut s = RenderSettings::default();
        assert_eq!(s.secondary.image_ray_ratio, 1.0);
        for bad in [-1.0, f32::NAN, f32::INFINITY, 2e6] {
            s.secondary.image_ray_ratio = bad;
            assert!(matches!(s.validate(), Err(Error::Settings(_))), "{bad}");
        }
        for good in [0.0, 0.5, 1e6] {
            s.secondary.image_ray_ratio = good;
            assert!(s.validate().is_ok(), "{good}");
        }
    }

    #[test]
    fn a_cluster_goes_without_its_image_below_the_ratio_alone() {
        let mut s = SecondarySettings::default();
        assert!(s.traces_without_image(1023, 1024) && !s.traces_without_image(1024, 1024));
        assert!(!s.traces_without_image(0, 1024), "a cluster without rays is neither");
        s.image_ray_ratio = 0.0;
        assert!(!s.traces_without_image(1, 1024));
        s.image_ray_ratio = 0.25;
        assert!(s.traces_without_image(255, 1024) && !s.traces_without_image(256, 1024));
    }
}
