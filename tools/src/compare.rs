//! `dofray compare TEST.exr REFERENCE.exr`: relative MSE, PSNR, SSIM and FLIP of a test image
//! against a reference (`dofray_engine::metrics`), a false-colour difference image, a JSON report,
//! and thresholds for a CI job.
//!
//! Exit status: 0 when every given threshold holds, 1 when one is exceeded (each named on
//! stderr), 2 on an error (unreadable file, sizes that differ, an output that cannot be written).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use dofray_engine::image_io;
use dofray_engine::metrics::{self, Comparison, Thresholds};

#[derive(clap::Args)]
pub struct CompareArgs {
    /// The image under test (linear EXR).
    pub test: PathBuf,
    /// The reference (linear EXR): relative MSE divides by it and FLIP takes it as its reference.
    pub reference: PathBuf,
    /// Write the per-pixel relative error as a false-colour PNG (magma, log scale: black at 0.1 %
    /// or less, pale yellow at 100 % or more).
    #[arg(long, value_name = "PNG")]
    pub diff: Option<PathBuf>,
    /// Write FLIP's per-pixel error map as a false-colour PNG (magma, 0 to 1).
    #[arg(long, value_name = "PNG")]
    pub flip_map: Option<PathBuf>,
    /// Write every figure, the thresholds and the verdict as JSON (an infinite PSNR is null).
    #[arg(long, value_name = "JSON")]
    pub json: Option<PathBuf>,
    /// Fail (exit 1) when the relative MSE is above this.
    #[arg(long, value_name = "X")]
    pub max_rel_mse: Option<f64>,
    /// Fail (exit 1) when the PSNR in dB is below this.
    #[arg(long, value_name = "DB")]
    pub min_psnr: Option<f64>,
    /// Fail (exit 1) when the mean SSIM is below this.
    #[arg(long, value_name = "S")]
    pub min_ssim: Option<f64>,
    /// Fail (exit 1) when the mean FLIP error is above this.
    #[arg(long, value_name = "F")]
    pub max_flip: Option<f64>,
    /// Largest image read, in pixels (a crafted header cannot make the reader allocate more).
    #[arg(long, value_name = "N", default_value_t = image_io::MAX_EXR_PIXELS)]
    pub max_pixels: u64,
}

/// Runs the command and turns its outcome into the documented exit status.
pub fn run(args: &CompareArgs) -> ExitCode {
    match compare(args) {
        Ok(failures) if failures.is_empty() => ExitCode::SUCCESS,
        Ok(failures) => {
            for f in &failures {
                eprintln!("dofray compare: threshold exceeded: {f}");
            }
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("dofray compare: {e}");
            ExitCode::from(2)
        }
    }
}

fn create_parent(path: &Path) -> Result<(), String> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display())),
        _ => Ok(()),
    }
}

fn psnr_text(p: f64) -> String {
    if p.is_infinite() && p > 0.0 {
        "inf (identical)".to_string()
    } else {
        format!("{p:.3} dB")
    }
}

fn print_table(args: &CompareArgs, c: &Comparison) {
    println!("test        {}", args.test.display());
    println!("reference   {}", args.reference.display());
    println!("size        {} x {}", c.width, c.height);
    println!("rel MSE     {:.6e}", c.rel_mse);
    println!("MSE         {:.6e}", c.mse);
    println!("PSNR        {}", psnr_text(c.psnr));
    println!("SSIM        {:.6}", c.ssim);
    println!("FLIP        {:.6}", c.flip);
    println!("max |a-b|   {:.6e}", c.max_abs_error);
    if c.nonfinite_values > 0 {
        println!("non-finite  {} values", c.nonfinite_values);
    }
}

/// The failed thresholds (empty: passed), or an error.
fn compare(args: &CompareArgs) -> Result<Vec<String>, Box<dyn std::error::Error>> {
    let test = image_io::read_exr_limited(&args.test, args.max_pixels)?;
    let reference = image_io::read_exr_limited(&args.reference, args.max_pixels)?;
    let c = metrics::compare(&test, &reference)?;
    let thresholds = Thresholds { max_rel_mse: args.max_rel_mse, min_psnr: args.min_psnr, min_ssim: args.min_ssim, max_flip: args.max_flip };
    let failures = thresholds.failures(&c);
    print_table(args, &c);
    if let Some(path) = &args.diff {
        create_parent(path)?;
        image_io::write_png_rgb8(path, c.width, c.height, &metrics::false_colour_difference(&test, &reference)?)?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.flip_map {
        create_parent(path)?;
        image_io::write_png_rgb8(path, c.width, c.height, &metrics::flip_false_colour(&test, &reference)?)?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.json {
        let mut report = serde_json::to_value(&c)?;
        let obj = report.as_object_mut().expect("a struct serialises to an object");
        obj.insert("test".into(), args.test.display().to_string().into());
        obj.insert("reference".into(), args.reference.display().to_string().into());
        obj.insert("thresholds".into(), serde_json::to_value(&thresholds)?);
        obj.insert("failures".into(), failures.clone().into());
        obj.insert("passed".into(), failures.is_empty().into());
        create_parent(path)?;
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n").map_err(|e| format!("writing {}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    println!("{}", if failures.is_empty() { "PASS" } else { "FAIL" });
    Ok(failures)
}
