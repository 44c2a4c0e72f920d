//! Every shader compiles with glslang and its SPIR-V passes spirv-val: both the modules built
//! into the library and a fresh compile of the glsl/ tree on disk.

use dofray_engine::vk::shaders::{self, SourceTree};

#[test]
fn every_embedded_shader_passes_spirv_val() {
    let checks = shaders::validate_all(&SourceTree::Embedded, "spirv-val");
    assert!(checks.len() >= 2, "only {} shaders found", checks.len());
    let failed: Vec<_> = checks.iter().filter(|c| c.error.is_some()).collect();
    assert!(failed.is_empty(), "{failed:#?}");
}

#[test]
fn the_glsl_tree_on_disk_compiles_and_validates() {
    let root = dofray_tests::repo_root().join("glsl");
    let checks = shaders::validate_all(&SourceTree::Dir(&root), "spirv-val");
    let embedded: Vec<&str> = shaders::compute_shaders().collect();
    assert_eq!(checks.iter().map(|c| c.path.as_str()).collect::<Vec<_>>(), embedded, "the binary is out of date with glsl/");
    let failed: Vec<_> = checks.iter().filter(|c| c.error.is_some()).collect();
    assert!(failed.is_empty(), "{failed:#?}");
}

#[test]
fn compile_errors_name_the_file_and_line() {
    let dir = std::env::temp_dir().join(format!("dofray-bad-glsl-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("broken")).unwrap();
    std::fs::write(dir.join("broken/pass.comp"), "#version 460\nlayout(local_size_x = 1) in;\nvoid main() {\n  undefined_thing = 1;\n}\n").unwrap();
    let checks = shaders::validate_all(&SourceTree::Dir(&dir), "spirv-val");
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(checks.len(), 1);
    let err = checks[0].error.as_deref().expect("a broken shader must fail");
    assert!(err.contains("broken/pass.comp:4"), "error does not name file and line: {err}");
}
