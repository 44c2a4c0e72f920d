//! `dofray view`: a window on the engine's device where depth of field is explored live.
//!
//! Place: the tools crate (the engine has no window dependency). `gpu` makes the instance, the
//! surface and the device the engine renders on (`Engine::from_external`), `swapchain` presents
//! (`present_compute` and `present.comp` its compute path, `host_buffer` its buffers),
//! `progressive` slices the lens samples into batches, `controls` turns input into camera and
//! setting changes, `compose` holds a frame's image and readout mask, `readout`/`font` make the
//! text, `script` replays timed input, `app` is the winit event loop that ties them together.

mod app;
mod compose;
mod controls;
mod font;
mod glyphs;
mod gpu;
mod host_buffer;
mod present_compute;
mod progressive;
mod readout;
mod script;
mod swapchain;

use std::path::PathBuf;

/// Every key and mouse binding, as `--help` and the `H` overlay list them.
pub const BINDINGS: &[(&str, &str)] = &[
    ("left click", "focus on the surface under the cursor (depth_at_pixel)"),
    ("left drag", "orbit around the focus point"),
    ("right drag", "pan"),
    ("wheel", "dolly in and out"),
    ("[ / ]", "halve / double the aperture radius"),
    ("F", "autofocus on the image centre (toggle)"),
    ("T", "tracer: reference <-> layered"),
    ("G", "glass: refract <-> fresnel"),
    ("D", "all-diffuse materials (toggle)"),
    ("S", "save the accumulation (EXR and PNG)"),
    ("H", "show / hide the key list"),
    ("Esc", "quit"),
];

const AFTER_HELP: &str = "Keys and mouse:
  left click   focus on the surface under the cursor (depth_at_pixel)
  left drag    orbit around the focus point
  right drag   pan
  wheel        dolly in and out
  [ / ]        halve / double the aperture radius
  F            autofocus on the image centre (toggle)
  T            tracer: reference <-> layered
  G            glass: refract <-> fresnel
  D            all-diffuse materials (toggle)
  S            save the accumulation (EXR and PNG, in --save-dir)
  H            show / hide the key list
  Esc          quit

Script (--script FILE): one event a line, `WHEN EVENT ARGS`, WHEN `f<frame>` (before that frame)
or `<ms>ms` (after that many milliseconds); events: click X Y, rclick X Y, drag left|right X0 Y0
X1 Y1, wheel STEPS, key NAME ([ ] f t g d s h escape), resize W H, minimize, restore,
screenshot PATH. `#` starts a comment.";

#[derive(clap::Args, Debug, Clone)]
#[command(after_help = AFTER_HELP)]
pub struct ViewArgs {
    /// Scene file (TOML); the bundled mirror-teapot scene when omitted.
    pub scene: Option<PathBuf>,
    /// Tracer to start with (T switches).
    #[arg(long, value_enum, default_value_t = crate::value_args::TracerArg::Reference)]
    pub tracer: crate::value_args::TracerArg,
    /// Lens samples per pixel the accumulation ends at (the image then equals `dofray render --spp N`).
    #[arg(long, default_value_t = 100)]
    pub spp: u32,
    /// Window (and image) size; the image follows the window when it is resized.
    #[arg(long, default_value = "800x600", value_parser = crate::parse_size)]
    pub size: (u32, u32),
    /// Device index or part of its name (see `dofray devices`).
    #[arg(long)]
    pub device: Option<String>,
    /// Khronos validation layer on; any message is printed and makes the exit status non-zero.
    #[arg(long)]
    pub validate: bool,
    /// Refractors at the start (G switches).
    #[arg(long, value_enum, default_value_t = crate::value_args::GlassArg::Refract)]
    pub glass: crate::value_args::GlassArg,
    /// Specular interactions a path may take, both tracers (as `dofray render --bounces`).
    #[arg(long, default_value_t = dofray_engine::settings::DEFAULT_BOUNCES)]
    pub bounces: u32,
    /// Render mirrors and refractors as diffuse (D switches).
    #[arg(long)]
    pub all_diffuse: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u32,
    /// Frame time the lens-sample batches are sized to hold, milliseconds.
    #[arg(long, default_value_t = 50.0)]
    pub target_ms: f64,
    /// Fixed lens samples a batch instead of batches sized to --target-ms (for reproducible runs).
    #[arg(long)]
    pub batch: Option<u32>,
    /// Timed input events to replay (see below).
    #[arg(long)]
    pub script: Option<PathBuf>,
    /// Write what the window shows to this PNG (and the linear accumulation to the .exr beside it)
    /// when the run ends (--frames, --exit-after, Esc).
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// End the run after this many frames.
    #[arg(long)]
    pub frames: Option<u64>,
    /// End the run after this many seconds.
    #[arg(long)]
    pub exit_after: Option<f64>,
    /// Where S writes its files.
    #[arg(long, default_value = "out")]
    pub save_dir: PathBuf,
    /// Present pass: "compute" (tone-maps into the swapchain image as a storage image), "copy"
    /// (tone-mapped on the host, copied from a buffer), or "auto" (compute where the surface
    /// allows storage use).
    #[arg(long, default_value = "auto")]
    pub present: String,
    /// No readout drawn over the image.
    #[arg(long)]
    pub no_readout: bool,
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_binding_is_in_the_help_text() {
        for (key, what) in super::BINDINGS {
            let line = super::AFTER_HELP.lines().find(|l| l.trim_start().starts_with(key)).unwrap_or_else(|| panic!("{key} not in --help"));
            assert!(line.contains(&what[..what.len().min(20)]), "{line:?} against {what:?}");
        }
    }
}

pub fn run(args: ViewArgs) -> Result<std::process::ExitCode, Box<dyn std::error::Error>> {
    app::run(args)
}
