//! `dofray view` in a real X server (issue 12): each test starts its own Xvfb display and drives
//! the viewer with `--script`, on lavapipe, with the validation layer on. Without an Xvfb binary
//! the tests print why and pass without running (tools/setup.sh installs it).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use dofray_engine::image_io;

/// An Xvfb server of this test's own; killed on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn xvfb(tag: u32) -> Option<Xvfb> {
    let found = std::env::var_os("PATH").is_some_and(|p| std::env::split_paths(&p).any(|d| d.join("Xvfb").is_file()));
    if !found {
        println!("SKIPPED: no Xvfb binary on PATH (Debian: apt-get install xvfb); the viewer tests did not run");
        return None;
    }
    // A display number of this process and test, away from the usual :0..:9.
    for attempt in 0..20 {
        let n = 100 + (std::process::id() % 200) * 20 + tag * 4 + attempt;
        if Path::new(&format!("/tmp/.X{n}-lock")).exists() {
            continue;
        }
        let child = Command::new("Xvfb")
            .args([format!(":{n}").as_str(), "-screen", "0", "1024x768x24", "-nolisten", "tcp"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .ok()?;
        let mut server = Xvfb { child, display: format!(":{n}") };
        let socket = PathBuf::from(format!("/tmp/.X11-unix/X{n}"));
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = server.child.try_wait() {
                break;
            }
            if socket.exists() {
                std::thread::sleep(Duration::from_millis(200));
                return Some(server);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = server.child.kill();
    }
    println!("SKIPPED: Xvfb would not start; the viewer tests did not run");
    None
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dofray_view_{}_{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn dofray() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dofray"));
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    c
}

/// Runs `dofray view ARGS --script` on the display; returns stdout, failing on a non-zero exit.
fn view(x: &Xvfb, dir: &Path, script: &str, args: &[&str]) -> String {
    let script_path = dir.join("script.txt");
    std::fs::write(&script_path, script).unwrap();
    let out = dofray()
        .env("DISPLAY", &x.display)
        .arg("view")
        .args(args)
        .args(["--validate", "--exit-after", "300", "--script"])
        .arg(&script_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "dofray view failed ({:?})\nstdout:\n{stdout}\nstderr:\n{stderr}", out.status);
    assert!(!stderr.contains("validation:"), "validation messages:\n{stderr}");
    stdout
}

fn read_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// The focus distance the viewer printed after the click.
fn clicked_depth(stdout: &str) -> f32 {
    let line = stdout.lines().find(|l| l.starts_with("focus: click at")).unwrap_or_else(|| panic!("no click in:\n{stdout}"));
    line.rsplit(' ').next().unwrap().parse().unwrap()
}

/// `present`: the present pass's path, "copy" (the host's tone map, the PNG's own bytes) or
/// "compute" (the shader's tone map, within one step of 255).
fn same_view_rendered(tracer: &str, present: &str, tag: u32) {
    let Some(x) = xvfb(tag) else { return };
    let d = scratch(&format!("{tracer}_{present}"));
    let shot = d.join("shot.png");
    // A click on the teapot, then the 8 samples in batches of 3 (3 + 3 + 2), then the screenshot.
    let stdout = view(
        &x,
        &d,
        "f1 click 80 62\n",
        // One bounce: a layered frame's later bounces cluster the rays of each batch of samples
        // (engine/src/secondary/bounces.rs), so their sums over batches differ from one render's
        // by the method's error, not by rounding (tests/progressive.rs measures how much).
        &["--size", "160x120", "--spp", "8", "--batch", "3", "--bounces", "1", "--tracer", tracer, "--present", present, "--no-readout", "--frames", "8", "--screenshot", shot.to_str().unwrap()],
    );
    assert!(stdout.contains("converged: 8 samples"), "{stdout}");
    assert!(stdout.contains(&format!("present: {present}")), "{stdout}");
    assert!(stdout.contains("screenshot:") && stdout.contains("(8 samples)"), "{stdout}");
    // The focus is the depth `depth_at_pixel` reports for the clicked pixel.
    let focus = clicked_depth(&stdout);
    let scene = dofray_engine::scene::file::load_scene(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenes/teapot_mirror.toml").as_ref()).unwrap();
    let mut engine = dofray_engine::Engine::new(&dofray_engine::EngineDesc::default()).unwrap();
    engine.set_scene(&scene).unwrap();
    let expected = engine.depth_at_pixel(&scene.camera, 160, 120, 80.0, 62.0).unwrap();
    drop(engine);
    assert!((focus - expected).abs() <= 0.01 * expected, "focus {focus} against depth_at_pixel {expected}");
    // `dofray render` of the same view at the same sample count: the same bits.
    let render = d.join("render.exr");
    let out = dofray()
        .args(["render", "--size", "160x120", "--spp", "8", "--bounces", "1", "--tracer", tracer, "--focus", &format!("{focus:?}"), "-o"])
        .arg(&render)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let a = image_io::read_exr(&shot.with_extension("exr")).unwrap();
    let b = image_io::read_exr(&render).unwrap();
    assert_eq!((a.width, a.height), (b.width, b.height));
    // The reference tracer adds every pixel's samples in order, however they are batched: the
    // same bits. The layered tracer's secondary stage adds its rays after each batch's primary
    // trace rather than after all of them: the same sum in another order, within rounding.
    let exact = tracer == "reference";
    let mut worst = 0.0f32;
    for (p, q) in a.pixels.iter().zip(&b.pixels) {
        for c in 0..3 {
            if exact {
                assert_eq!(p[c].to_bits(), q[c].to_bits(), "a pixel differs from `dofray render` ({tracer}): {p:?} against {q:?}");
            }
            worst = worst.max((p[c] - q[c]).abs() / q[c].abs().max(1e-3));
        }
    }
    assert!(worst <= 1e-5, "largest relative difference {worst} ({tracer})");
    // What the window showed is the tone-mapped PNG `render` writes (within one step of 255
    // where the linear values differ by rounding or the GPU's pow rounds otherwise).
    let (sw, sh, shown) = read_png(&shot);
    let (rw, rh, rendered) = read_png(&render.with_extension("png"));
    assert_eq!((sw, sh), (rw, rh));
    let steps = shown.iter().zip(&rendered).map(|(s, r)| s.abs_diff(*r)).max().unwrap_or(0);
    assert!(steps <= if exact && present == "copy" { 0 } else { 1 }, "the shown image differs from the rendered PNG by {steps}/255 ({tracer}, {present})");
    println!("{tracer}, present {present}: focus {focus} (depth_at_pixel {expected}); largest relative difference from `dofray render` {worst:e}, PNG {steps}/255");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_click_focuses_and_the_converged_window_equals_render_reference() {
    same_view_rendered("reference", "copy", 0);
}

#[test]
fn the_compute_present_pass_shows_the_render_within_a_step() {
    same_view_rendered("reference", "compute", 4);
}

#[test]
fn a_click_focuses_and_the_converged_window_equals_render_layered() {
    same_view_rendered("layered", "compute", 1);
}

#[test]
fn resize_and_minimize_in_the_middle_of_accumulation_restart_at_the_new_size() {
    let Some(x) = xvfb(2) else { return };
    let d = scratch("resize");
    let shot = d.join("shot.png");
    // 12 samples in batches of 2: the resize comes after the first batch, the minimize two
    // batches into the new size's accumulation; nothing is rendered until the restore.
    let stdout = view(
        &x,
        &d,
        "f2 resize 192 144\nf5 minimize\nf9 restore\n",
        &["--size", "160x120", "--spp", "12", "--batch", "2", "--frames", "24", "--screenshot", shot.to_str().unwrap()],
    );
    for want in ["resized: 192x144", "samples 0/12  (restarted: size 192x144)", "minimized", "restored", "converged: 12 samples", "(12 samples)"] {
        assert!(stdout.contains(want), "no {want:?} in:\n{stdout}");
    }
    let after_resize = &stdout[stdout.find("restarted: size").unwrap()..];
    let (min, restore) = (after_resize.find("minimized").unwrap(), after_resize.find("restored").unwrap());
    assert!(!after_resize[..min].contains("converged"), "the minimize came after convergence:\n{stdout}");
    assert!(!after_resize[min..restore].contains("converged"), "rendered while minimized:\n{stdout}");
    let (w, h, _) = read_png(&shot);
    assert_eq!((w, h), (192, 144));
    let exr = image_io::read_exr(&shot.with_extension("exr")).unwrap();
    assert_eq!((exr.width, exr.height), (192, 144));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn switching_tracer_and_glass_restarts_and_the_readout_says_so() {
    let Some(x) = xvfb(3) else { return };
    let d = scratch("switch");
    let shot = d.join("shot.png");
    let plain = d.join("plain.png");
    let args = ["--size", "96x72", "--spp", "4", "--batch", "2", "--frames", "12"];
    let script = "f3 key t\nf7 key g\n";
    let stdout = view(&x, &d, script, &[&args[..], &["--screenshot", shot.to_str().unwrap()]].concat());
    // The readout's first line, printed as drawn at each restart.
    for want in ["samples 0/4  (restarted: tracer layered)", "samples 0/4  (restarted: glass fresnel)"] {
        assert!(stdout.contains(want), "no {want:?} in:\n{stdout}");
    }
    assert_eq!(stdout.matches("converged: 4 samples").count(), 3, "{stdout}");
    // The readout is in the screenshot: the same run without it differs in the text's corner only.
    view(&x, &d, script, &[&args[..], &["--no-readout", "--screenshot", plain.to_str().unwrap()]].concat());
    let ((w, _, a), (_, _, b)) = (read_png(&shot), read_png(&plain));
    let w = w as usize;
    let differs = |y0: usize, y1: usize| (y0..y1).any(|y| a[y * w * 3..(y + 1) * w * 3] != b[y * w * 3..(y + 1) * w * 3]);
    assert!(differs(0, 12), "no readout drawn in the first text line");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn gestures_restart_a_click_on_the_sky_keeps_the_focus_and_keys_act() {
    let Some(x) = xvfb(5) else { return };
    let d = scratch("gestures");
    let saves = d.join("saves");
    let script = "f1 click 3 3\nf2 drag left 10 10 40 10\nf4 wheel 1\nf6 drag right 10 10 20 20\nf8 key s\nf9 key f\nf10 key ]\nf11 key h\n";
    let stdout = view(&x, &d, script, &["--size", "96x72", "--spp", "2", "--batch", "2", "--frames", "14", "--save-dir", saves.to_str().unwrap()]);
    assert!(stdout.contains("focus: click at (3, 3) sees no surface; kept"), "{stdout}");
    assert!(stdout.matches("(restarted: camera)").count() >= 3, "{stdout}");
    assert!(stdout.contains("focus: autofocus at (48, 36) depth"), "{stdout}");
    assert!(stdout.contains("(restarted: aperture)"), "{stdout}");
    assert!(saves.join("view-0.exr").is_file() && saves.join("view-0.png").is_file(), "{stdout}");
    let _ = std::fs::remove_dir_all(&d);
}
