//! The `dofray` program on hostile arguments and files (issue 10): each must end in an exit
//! status and a message, quickly, and leave no output behind.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

fn dofray() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dofray"))
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dofray_cli_{}_{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const SCENE: &str = "[camera]\nposition = [0, 1, 2]\ntarget = [0, 0, 0]\nyfov_degrees = 45\n[[object]]\nshape = \"box\"\n";

/// Runs with a deadline; returns (status, stderr).
fn run(cmd: &mut Command, secs: u64) -> (i32, String) {
    let start = Instant::now();
    let out = cmd.output().unwrap();
    assert!(start.elapsed() < Duration::from_secs(secs), "took {:?}", start.elapsed());
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn an_output_that_is_not_exr_is_refused_before_rendering() {
    let d = scratch("png");
    std::fs::write(d.join("s.toml"), SCENE).unwrap();
    let (code, err) = run(dofray().args(["render", "--size", "8x8", "--spp", "1", "-o"]).arg(d.join("x.png")).arg(d.join("s.toml")), 30);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("must end in .exr"), "{err}");
    assert!(!d.join("x.png").exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn budget_flag_is_range_checked_and_a_frame_over_it_writes_nothing() {
    let d = scratch("budget");
    std::fs::write(d.join("s.toml"), SCENE).unwrap();
    let out = d.join("o.exr");
    for bad in ["0", "1152921504606846976"] {
        let (code, err) = run(dofray().args(["render", "--budget-mib", bad, "-o"]).arg(&out).arg(d.join("s.toml")), 30);
        assert_eq!(code, 2, "{bad}: {err}");
        assert!(err.contains("--budget-mib"), "{err}");
    }
    let (code, err) = run(dofray().args(["render", "--validate", "--size", "800x600", "--spp", "1", "--budget-mib", "1", "-o"]).arg(&out).arg(d.join("s.toml")), 60);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("budget"), "{err}");
    assert!(!out.exists(), "an output was written");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn special_files_fail_fast_as_scenes_and_as_compare_inputs() {
    let d = scratch("special");
    let fifo = d.join("fifo");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    for scene in [PathBuf::from("/dev/zero"), PathBuf::from("/dev/urandom"), fifo.clone()] {
        let (code, err) = run(dofray().args(["render", "-o"]).arg(d.join("o.exr")).arg(&scene), 30);
        assert_eq!(code, 1, "{}: {err}", scene.display());
        assert!(err.contains("not a regular file"), "{err}");
    }
    let (code, err) = run(dofray().arg("compare").arg(&fifo).arg("/dev/zero"), 30);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("not a regular file"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}
