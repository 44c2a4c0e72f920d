//! `dofray compare` and `dofray_engine::metrics`: identical images, analytic differences, SSIM
//! against an independent direct evaluation, FLIP sanity, errors, and the CLI's exit codes.
//! No Vulkan device is needed.
//!
//! The CLI tests run the `dofray` binary next to this test's directory in the target dir
//! (`target/release/dofray`; `tools/test.sh` builds it first with `cargo build --workspace
//! --all-targets`), or the one named by `DOFRAY_BIN`.

use std::path::{Path, PathBuf};
use std::process::Command;

use dofray_engine::image_io::{self, linear_to_srgb, Image};
use dofray_engine::metrics::{self, Thresholds};

fn img(w: u32, h: u32, f: impl Fn(u32, u32) -> [f32; 3]) -> Image {
    Image { width: w, height: h, pixels: (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| f(x, y)).collect() }
}

/// A deterministic, textured image with values in [0.1, 0.85] (no clamping anywhere).
fn texture(x: u32, y: u32) -> [f32; 3] {
    let h = |k: u32| {
        let mut v = x.wrapping_mul(0x9E37_79B1) ^ y.wrapping_mul(0x85EB_CA77) ^ k.wrapping_mul(0xC2B2_AE3D);
        v ^= v >> 15;
        v = v.wrapping_mul(0x2C1B_3C6D);
        v ^= v >> 12;
        (v % 1024) as f32 / 1023.0
    };
    let smooth = 0.5 + 0.25 * ((x as f32 * 0.3).sin() * (y as f32 * 0.2).cos());
    [0.1 + 0.75 * (0.7 * smooth + 0.3 * h(0)), 0.1 + 0.75 * h(1), 0.1 + 0.75 * smooth]
}

fn srgb_to_linear(s: f64) -> f32 {
    (if s <= 0.04045 { s / 12.92 } else { ((s + 0.055) / 1.055).powf(2.4) }) as f32
}

fn close(got: f64, want: f64, tol: f64, what: &str) {
    assert!((got - want).abs() <= tol * want.abs().max(1.0), "{what}: got {got}, want {want}");
}

#[test]
fn identical_images_have_zero_error() {
    // An HDR image too: values above 1 and exact zeros.
    for a in [img(64, 48, texture), img(20, 9, |x, y| [x as f32 * 0.3, 0.0, (y as f32).powi(2)])] {
        let c = metrics::compare(&a, &a).unwrap();
        assert_eq!((c.width, c.height), (a.width, a.height));
        assert_eq!(c.mse, 0.0);
        assert_eq!(c.rel_mse, 0.0);
        assert_eq!(c.max_abs_error, 0.0);
        assert_eq!(c.psnr, f64::INFINITY);
        assert!((c.ssim - 1.0).abs() < 1e-12, "SSIM {}", c.ssim);
        assert_eq!(c.flip, 0.0);
        assert_eq!(c.nonfinite_values, 0);
        assert!(metrics::flip_map(&a, &a).unwrap().iter().all(|&v| v == 0.0));
        let strict = Thresholds { max_rel_mse: Some(0.0), min_psnr: Some(1e300), min_ssim: Some(1.0 - 1e-9), max_flip: Some(0.0) };
        assert!(strict.failures(&c).is_empty());
    }
}

#[test]
fn constant_offset_gives_analytic_errors() {
    // Reference 0.5, test 0.625 everywhere: d = 1/8, exact in f32.
    let b = img(16, 16, |_, _| [0.5; 3]);
    let a = img(16, 16, |_, _| [0.625; 3]);
    let c = metrics::compare(&a, &b).unwrap();
    close(c.mse, 1.0 / 64.0, 1e-12, "MSE");
    close(c.rel_mse, (1.0 / 64.0) / (0.25 + 0.01), 1e-12, "relMSE");
    close(c.psnr, 10.0 * 64f64.log10(), 1e-12, "PSNR"); // 18.0618 dB
    close(c.max_abs_error, 0.125, 1e-12, "max abs");

    // A textured reference with the same offset: MSE is d², relMSE is d² times the mean of
    // 1 / (b² + 0.01) over pixels and channels, PSNR is -20 log10 d (no value leaves [0, 1]).
    let d = 0.0625f32;
    let b = img(40, 30, texture);
    let a = Image { pixels: b.pixels.iter().map(|p| p.map(|v| v + d)).collect(), ..b.clone() };
    let c = metrics::compare(&a, &b).unwrap();
    let n = (b.pixels.len() * 3) as f64;
    // (v + d) - v is d up to the rounding of v + d in f32.
    let want_mse = b.pixels.iter().flatten().map(|&v| ((v + d) - v) as f64).map(|e| e * e).sum::<f64>() / n;
    close(want_mse, (d * d) as f64, 1e-6, "f32 rounding of the offset");
    close(c.mse, want_mse, 1e-12, "MSE");
    let want_rel = b.pixels.iter().flatten().map(|&v| (d as f64).powi(2) / ((v as f64).powi(2) + 0.01)).sum::<f64>() / n;
    close(c.rel_mse, want_rel, 1e-6, "relMSE");
    close(c.psnr, -20.0 * (d as f64).log10(), 1e-6, "PSNR"); // 24.08 dB

    // PSNR clamps to [0, 1]; MSE does not. Reference 0.9, test 1.4: clamped difference 0.1.
    let c = metrics::compare(&img(8, 8, |_, _| [1.4; 3]), &img(8, 8, |_, _| [0.9; 3])).unwrap();
    close(c.mse, 0.25, 1e-6, "unclamped MSE");
    close(c.psnr, 20.0, 1e-5, "clamped PSNR");
    close(c.rel_mse, 0.25 / (0.81 + 0.01), 1e-6, "relMSE");

    // relMSE divides by the reference, the second argument.
    let (lo, hi) = (img(4, 4, |_, _| [0.0; 3]), img(4, 4, |_, _| [1.0; 3]));
    close(metrics::rel_mse(&hi, &lo).unwrap(), 1.0 / 0.01, 1e-12, "relMSE over a black reference");
    close(metrics::rel_mse(&lo, &hi).unwrap(), 1.0 / 1.01, 1e-12, "relMSE over a white reference");
}

/// SSIM evaluated directly from its definition: for each pixel and channel, Gaussian-weighted
/// (11 x 11, σ 1.5, cut to the image and renormalised) means, variances and covariance of the
/// sRGB-encoded values, with no separable filtering and no shared code with the engine.
fn ssim_direct(a: &Image, b: &Image) -> f64 {
    let (w, h) = (a.width as i64, a.height as i64);
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let mut total = 0.0;
    for c in 0..3 {
        let enc = |im: &Image, x: i64, y: i64| linear_to_srgb(im.pixels[(y * w + x) as usize][c]) as f64;
        for y in 0..h {
            for x in 0..w {
                let (mut sw, mut mx, mut my) = (0.0, 0.0, 0.0);
                let mut pts = Vec::new();
                for dy in -5i64..=5 {
                    for dx in -5i64..=5 {
                        let (xx, yy) = (x + dx, y + dy);
                        if xx < 0 || yy < 0 || xx >= w || yy >= h {
                            continue;
                        }
                        let g = (-((dx * dx + dy * dy) as f64) / (2.0 * 1.5 * 1.5)).exp();
                        let (u, v) = (enc(a, xx, yy), enc(b, xx, yy));
                        sw += g;
                        mx += g * u;
                        my += g * v;
                        pts.push((g, u, v));
                    }
                }
                mx /= sw;
                my /= sw;
                let (mut vx, mut vy, mut cxy) = (0.0, 0.0, 0.0);
                for (g, u, v) in pts {
                    vx += g * (u - mx) * (u - mx);
                    vy += g * (v - my) * (v - my);
                    cxy += g * (u - mx) * (v - my);
                }
                vx /= sw;
                vy /= sw;
                cxy /= sw;
                total += ((2.0 * mx * my + c1) * (2.0 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2));
            }
        }
    }
    total / (3 * w * h) as f64
}

#[test]
fn ssim_of_constant_images_is_the_luminance_term() {
    // Constant windows: σ = 0, so SSIM = (2 μx μy + C1) / (μx² + μy² + C1) exactly.
    let c1 = 1e-4;
    for (p, q) in [(0.2f64, 0.4f64), (0.5, 0.5), (0.05, 0.9), (0.0, 1.0)] {
        let a = img(15, 13, |_, _| [srgb_to_linear(p); 3]);
        let b = img(15, 13, |_, _| [srgb_to_linear(q); 3]);
        let (x, y) = (linear_to_srgb(srgb_to_linear(p)) as f64, linear_to_srgb(srgb_to_linear(q)) as f64);
        let want = (2.0 * x * y + c1) / (x * x + y * y + c1);
        close(metrics::ssim(&a, &b).unwrap(), want, 1e-9, &format!("SSIM of constants {p} and {q}"));
    }
}

#[test]
fn ssim_matches_a_direct_evaluation() {
    let a = img(37, 23, texture);
    // A contrast-reduced copy (in sRGB: 0.5 + 0.6 (s - 0.5)), a brightened copy, an inverted
    // copy and an unrelated image: structure, contrast and luminance terms each differ.
    let map = |f: &dyn Fn(f64) -> f64| Image { pixels: a.pixels.iter().map(|p| p.map(|v| srgb_to_linear(f(linear_to_srgb(v) as f64)))).collect(), ..a.clone() };
    let cases = [
        map(&|s| 0.5 + 0.6 * (s - 0.5)),
        map(&|s| s + 0.1),
        map(&|s| 1.0 - s),
        img(37, 23, |x, y| texture(y + 11, x * 3 + 1)),
        img(37, 23, |x, y| if (x / 4 + y / 3) % 2 == 0 { [0.8, 0.05, 0.3] } else { [0.1, 0.6, 0.02] }),
    ];
    let mut previous = Vec::new();
    for b in &cases {
        let got = metrics::ssim(&a, b).unwrap();
        let want = ssim_direct(&a, b);
        close(got, want, 1e-9, "SSIM against the direct evaluation");
        close(metrics::ssim(b, &a).unwrap(), got, 1e-12, "SSIM is symmetric");
        assert!((-1.0..1.0 - 1e-3).contains(&got), "SSIM {got}");
        previous.push(got);
    }
    // The inverted copy is anti-correlated: negative SSIM.
    assert!(previous[2] < 0.0, "inverted copy SSIM {}", previous[2]);
    // A small image (smaller than the window) works too.
    let (s, t) = (img(3, 2, texture), img(3, 2, |x, y| texture(x + 1, y)));
    close(metrics::ssim(&s, &t).unwrap(), ssim_direct(&s, &t), 1e-9, "SSIM of a 3 x 2 image");
}

#[test]
fn ssim_falls_as_contrast_is_reduced() {
    let a = img(48, 32, texture);
    let scaled = |k: f64| Image { pixels: a.pixels.iter().map(|p| p.map(|v| srgb_to_linear(0.5 + k * (linear_to_srgb(v) as f64 - 0.5)))).collect(), ..a.clone() };
    let values: Vec<f64> = [1.0, 0.9, 0.7, 0.5, 0.3, 0.1].iter().map(|&k| metrics::ssim(&a, &scaled(k)).unwrap()).collect();
    assert!((values[0] - 1.0).abs() < 1e-6, "{values:?}");
    assert!(values.windows(2).all(|w| w[1] < w[0]), "SSIM not decreasing with the contrast: {values:?}");
}

#[test]
fn flip_grows_with_the_difference() {
    let b = img(96, 64, texture);
    let offsets = [0.0f32, 0.01, 0.03, 0.1, 0.2, 0.4];
    let flips: Vec<f64> = offsets
        .iter()
        .map(|&d| {
            let a = Image { pixels: b.pixels.iter().map(|p| p.map(|v| v + d)).collect(), ..b.clone() };
            metrics::flip(&a, &b).unwrap()
        })
        .collect();
    assert_eq!(flips[0], 0.0);
    assert!(flips.windows(2).all(|w| w[1] > w[0]), "FLIP not increasing with the offset: {flips:?}");
    assert!(flips.iter().all(|&f| (0.0..=1.0).contains(&f)), "{flips:?}");
    // A black test image against a white reference is about as different as it gets.
    let f = metrics::flip(&img(32, 32, |_, _| [0.0; 3]), &img(32, 32, |_, _| [1.0; 3])).unwrap();
    assert!(f > 0.9 && f <= 1.0, "black against white: FLIP {f}");
    // A single changed pixel is a local error: the map peaks there.
    let mut a = b.clone();
    a.pixels[20 * 96 + 50] = [1.0, 0.0, 1.0];
    let map = metrics::flip_map(&a, &b).unwrap();
    let peak = map.iter().enumerate().max_by(|x, y| x.1.total_cmp(y.1)).unwrap().0;
    assert_eq!(peak, 20 * 96 + 50);
    assert!(map[5 * 96 + 5] == 0.0, "a far pixel has error {}", map[5 * 96 + 5]);
}

#[test]
fn sizes_that_differ_are_an_error() {
    let (a, b) = (img(8, 6, texture), img(6, 8, texture));
    let e = metrics::compare(&a, &b).unwrap_err().to_string();
    assert!(e.contains("sizes differ") && e.contains("8 x 6") && e.contains("6 x 8"), "{e}");
    assert!(metrics::mse(&a, &b).is_err());
    assert!(metrics::rel_mse(&a, &b).is_err());
    assert!(metrics::psnr(&a, &b).is_err());
    assert!(metrics::ssim(&a, &b).is_err());
    assert!(metrics::flip(&a, &b).is_err());
    assert!(metrics::false_colour_difference(&a, &b).is_err());
    let empty = img(0, 0, texture);
    assert!(metrics::compare(&empty, &empty).is_err());
    let broken = Image { width: 4, height: 4, pixels: vec![[0.0; 3]; 15] };
    assert!(metrics::compare(&broken, &img(4, 4, texture)).is_err());
}

#[test]
fn false_colour_difference_follows_the_documented_scale() {
    let lut = metrics::magma();
    // Reference 1.0 everywhere; per-pixel relative errors 0, 1e-3, 1e-2, 1e-1, 1 and 10:
    // |a - b| = r sqrt(b² + 0.01) for a grey pixel.
    let rs = [0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0];
    let b = img(rs.len() as u32, 1, |_, _| [1.0; 3]);
    let a = img(rs.len() as u32, 1, |x, _| [(1.0 + rs[x as usize] * 1.01f64.sqrt()) as f32; 3]);
    let errors = metrics::relative_error_map(&a, &b).unwrap();
    for (e, r) in errors.iter().zip(rs) {
        close(*e, r, 1e-5, "relative error");
    }
    let rgb = metrics::false_colour_difference(&a, &b).unwrap();
    assert_eq!(rgb.len(), rs.len() * 3);
    let px: Vec<[u8; 3]> = rgb.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    assert_eq!(px[0], lut[0]);
    assert_eq!(px[1], lut[0]);
    assert_eq!(px[2], lut[85]);
    assert_eq!(px[3], lut[170]);
    assert_eq!(px[4], lut[255]);
    assert_eq!(px[5], lut[255]);
    // Magma runs from black to pale yellow, brighter all the way (its lightness is monotone in
    // CAM02-UCS; in Rec. 601 luma of the 8-bit table, over any 8 steps).
    let lum = |p: [u8; 3]| p[0] as u32 * 299 + p[1] as u32 * 587 + p[2] as u32 * 114;
    assert!(lum(lut[0]) < 10_000 && lum(lut[255]) > 200_000);
    let bad: Vec<usize> = (0..256 - 8).filter(|&i| lum(lut[i + 8]) <= lum(lut[i])).collect();
    assert!(bad.is_empty(), "magma not brighter over 8 steps at {bad:?}");
}

// ---- the CLI ----------------------------------------------------------------------------------

fn dofray_bin() -> PathBuf {
    if let Ok(p) = std::env::var("DOFRAY_BIN") {
        return p.into();
    }
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).expect("test executable in target/<profile>/deps");
    let bin = dir.join(format!("dofray{}", std::env::consts::EXE_SUFFIX));
    assert!(bin.exists(), "{} not found: build it first with `cargo build --release -p dofray` (tools/test.sh does), or set DOFRAY_BIN", bin.display());
    bin
}

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

fn dofray(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Run {
    let out = Command::new(dofray_bin()).args(args.iter().map(|a| a.as_ref())).output().expect("run dofray");
    let r = Run { code: out.status.code().expect("exit code"), stdout: String::from_utf8_lossy(&out.stdout).into(), stderr: String::from_utf8_lossy(&out.stderr).into() };
    assert!(!r.stderr.contains("unrecognized subcommand"), "{} is older than `compare`: rebuild it", dofray_bin().display());
    r
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dofray-compare-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn cli_exit_codes_and_outputs() {
    let dir = temp_dir("cli");
    let reference = img(40, 30, texture);
    let offset = Image { pixels: reference.pixels.iter().map(|p| p.map(|v| v + 0.0625)).collect(), ..reference.clone() };
    let (r, t, small) = (dir.join("ref.exr"), dir.join("test.exr"), dir.join("small.exr"));
    image_io::write_exr_image(&r, &reference).unwrap();
    image_io::write_exr_image(&t, &offset).unwrap();
    image_io::write_exr_image(&small, &img(10, 10, texture)).unwrap();
    let c = metrics::compare(&offset, &reference).unwrap();

    // Identical: exit 0, infinite PSNR, JSON with null PSNR, diff image all black.
    let (json, diff) = (dir.join("out/same.json"), dir.join("out/same.png"));
    let run = dofray(&[&"compare", &r, &r, &"--json", &json, &"--diff", &diff, &"--max-rel-mse", &"0", &"--max-flip", &"0"]);
    assert_eq!(run.code, 0, "stdout:\n{}\nstderr:\n{}", run.stdout, run.stderr);
    assert!(run.stdout.contains("inf") && run.stdout.contains("PASS"), "{}", run.stdout);
    let text = std::fs::read_to_string(&json).unwrap();
    for field in ["\"psnr\": null", "\"rel_mse\": 0.0", "\"flip\": 0.0", "\"ssim\": 1.0", "\"passed\": true", "\"width\": 40", "\"height\": 30", "\"max_abs_error\": 0.0"] {
        assert!(text.contains(field), "{field} not in\n{text}");
    }
    let png = std::fs::read(&diff).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 40);
    assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 30);

    // Thresholds that hold: exit 0.
    let loose = [&"--max-rel-mse" as &dyn AsRef<std::ffi::OsStr>, &"1", &"--min-psnr", &"20", &"--min-ssim", &"0.1", &"--max-flip", &"0.9"];
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"compare", &t, &r];
    args.extend(loose);
    let run = dofray(&args);
    assert_eq!(run.code, 0, "{}\n{}", run.stdout, run.stderr);

    // Each threshold that fails: exit 1 and the flag named.
    let rel = format!("{}", c.rel_mse * 0.5);
    let psnr = format!("{}", c.psnr + 1.0);
    let ssim = format!("{}", (c.ssim + 1.0) / 2.0);
    let flip = format!("{}", c.flip * 0.5);
    for (flag, value) in [("--max-rel-mse", &rel), ("--min-psnr", &psnr), ("--min-ssim", &ssim), ("--max-flip", &flip)] {
        let run = dofray(&[&"compare", &t, &r, &flag, value]);
        assert_eq!(run.code, 1, "{flag} {value}: {}\n{}", run.stdout, run.stderr);
        assert!(run.stderr.contains(flag) && run.stderr.contains("threshold exceeded"), "{flag}: {}", run.stderr);
        assert!(run.stdout.contains("FAIL"));
    }
    // Failed thresholds are in the JSON too.
    let json = dir.join("fail.json");
    assert_eq!(dofray(&[&"compare", &t, &r, &"--max-rel-mse", &rel, &"--json", &json]).code, 1);
    let text = std::fs::read_to_string(&json).unwrap();
    assert!(text.contains("\"passed\": false") && text.contains("--max-rel-mse"), "{text}");

    // The CLI prints the library's figures (read back from EXR, which is exact for f32).
    let run = dofray(&[&"compare", &t, &r]);
    assert!(run.stdout.contains(&format!("{:.6e}", c.rel_mse)), "{:.6e} not in\n{}", c.rel_mse, run.stdout);

    // Errors: exit 2.
    let missing = dir.join("missing.exr");
    let run = dofray(&[&"compare", &missing, &r]);
    assert_eq!(run.code, 2, "{}", run.stderr);
    assert!(run.stderr.contains("missing.exr"), "{}", run.stderr);
    let not_exr = dir.join("not.exr");
    std::fs::write(&not_exr, b"not an EXR file").unwrap();
    assert_eq!(dofray(&[&"compare", &not_exr, &r]).code, 2);
    let run = dofray(&[&"compare", &small, &r, &"--max-rel-mse", &"1"]);
    assert_eq!(run.code, 2, "{}", run.stderr);
    assert!(run.stderr.contains("sizes differ"), "{}", run.stderr);

    std::fs::remove_dir_all(&dir).ok();
}
