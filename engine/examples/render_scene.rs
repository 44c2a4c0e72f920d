//! Renders a scene file with the image-space (layered) tracer and writes a linear EXR and a
//! tone-mapped PNG beside it, then prints where the frame's time went. The smallest complete use
//! of the engine as a library:
//!
//! ```sh
//! cargo run --release -p dofray-engine --example render_scene -- scenes/teapot_mirror.toml out/example.exr
//! ```

use dofray_engine::{image_io, scene, Engine, EngineDesc, RenderSettings, Tracer};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let scene_path = args.next().unwrap_or_else(|| "scenes/teapot_mirror.toml".into());
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "out/example.exr".into()));

    let scene = scene::file::load_scene(scene_path.as_ref())?;
    let mut engine = Engine::new(&EngineDesc::default())?;
    println!("device: {}", engine.device_info().name);
    engine.set_scene(&scene)?;
    let settings = RenderSettings { width: 320, height: 240, lens_samples: 16, tracer: Tracer::Layered, ..RenderSettings::default() };
    let frame = engine.render(&scene.camera, &settings, None)?;

    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    image_io::write_exr(&out, &frame)?;
    image_io::write_png(&out.with_extension("png"), &image_io::Image::from(&frame))?;
    for t in &frame.timings {
        println!("{:<40} {:>9.2} ms", t.name, t.ms);
    }
    println!("{:<40} {:>9.2} ms, peak {:.1} MiB", "frame", frame.wall_seconds * 1e3, frame.memory.peak_bytes as f64 / (1 << 20) as f64);
    println!("wrote {}", out.display());
    Ok(())
}
