//! Hostile scene files, glTF files and images (issue 10): nothing a file names may be read from
//! outside the directory of the file that names it, nothing but a regular file is read, every
//! read is bounded by its cap whatever length the OS reports, and every count is charged to the
//! scene's budget before the work it causes. No GPU: these are the loaders alone.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use dofray_engine::scene::file::{load_scene, parse_scene, SceneError};
use dofray_engine::scene::gltf_import::{import_gltf, import_gltf_bytes};
use dofray_engine::scene::mesh::Budget;
use dofray_tests::hostile::{png_without_pixels, quad_bin, quad_json, scratch_dir};
use serde_json::json;

/// Runs `f` on a thread and fails the test if it takes longer than `secs`: a read of a FIFO or of
/// /dev/zero must fail at once, not block or grow.
fn within<T: Send + 'static>(secs: u64, what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(Duration::from_secs(secs)).unwrap_or_else(|_| panic!("{what}: still running after {secs} s"))
}

fn write_gltf(dir: &Path, name: &str, json: &serde_json::Value) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, json.to_string()).unwrap();
    path
}

/// The quad with its buffer at `uri`.
fn quad_with_buffer_uri(uri: &str) -> serde_json::Value {
    let mut j = quad_json();
    j["buffers"][0]["uri"] = json!(uri);
    j
}

fn refused(e: &SceneError) -> bool {
    matches!(e, SceneError::Forbidden { .. })
}

#[test]
fn buffer_uris_outside_the_gltf_directory_are_refused() {
    let root = scratch_dir("outside");
    let inner = root.join("inner");
    std::fs::create_dir_all(&inner).unwrap();
    // A file one level up that would load as a valid buffer: only the path may refuse it.
    std::fs::write(root.join("secret.bin"), quad_bin()).unwrap();
    std::os::unix::fs::symlink(root.join("secret.bin"), inner.join("link.bin")).unwrap();
    let cases = [
        "/etc/passwd",
        "../secret.bin",
        "..%2Fsecret.bin",
        "%2E%2E%2Fsecret.bin",
        "sub/../../secret.bin",
        "%2Fetc%2Fpasswd",
        "link.bin",
    ];
    for uri in cases {
        let path = write_gltf(&inner, "scene.gltf", &quad_with_buffer_uri(uri));
        let e = import_gltf(&path, &Budget::default()).expect_err(uri);
        assert!(refused(&e), "{uri}: {e}");
        assert!(e.to_string().contains(uri), "the error names the URI {uri}: {e}");
    }
    // The same URIs as a texture: refused alike.
    for uri in ["/etc/passwd", "../secret.bin", "link.bin"] {
        let mut j = quad_json();
        j["buffers"][0]["uri"] = json!("quad.bin");
        j["images"] = json!([{ "uri": uri }]);
        j["textures"] = json!([{ "source": 0 }]);
        j["materials"] = json!([{ "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 } } }]);
        j["meshes"][0]["primitives"][0]["material"] = json!(0);
        std::fs::write(inner.join("quad.bin"), quad_bin()).unwrap();
        let path = write_gltf(&inner, "textured.gltf", &j);
        let e = import_gltf(&path, &Budget::default()).expect_err(uri);
        assert!(refused(&e), "image {uri}: {e}");
    }
    // Inside the directory, through a subdirectory and a symbolic link that stays inside: fine.
    std::fs::create_dir_all(inner.join("sub")).unwrap();
    std::fs::write(inner.join("sub/quad.bin"), quad_bin()).unwrap();
    std::os::unix::fs::symlink(inner.join("sub/quad.bin"), inner.join("inside_link.bin")).unwrap();
    for uri in ["sub/quad.bin", "sub/../sub/quad.bin", "inside_link.bin", "sub%2Fquad.bin"] {
        let path = write_gltf(&inner, "ok.gltf", &quad_with_buffer_uri(uri));
        assert_eq!(import_gltf(&path, &Budget::default()).expect(uri).mesh.triangles.len(), 2, "{uri}");
    }
    // Bytes handed over without a directory may not name files at all.
    let e = import_gltf_bytes(quad_with_buffer_uri("sub/quad.bin").to_string().as_bytes(), None, Path::new("mem.gltf"), &Budget::default())
        .unwrap_err();
    assert!(matches!(e, SceneError::Unsupported { .. }), "{e}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn device_files_fifos_and_directories_fail_fast() {
    let dir = scratch_dir("special");
    let fifo = dir.join("pipe.bin");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    std::fs::create_dir_all(dir.join("a_directory.bin")).unwrap();
    // A FIFO and a directory inside the glTF's directory, named as buffers.
    for uri in ["pipe.bin", "a_directory.bin"] {
        let path = write_gltf(&dir, "scene.gltf", &quad_with_buffer_uri(uri));
        let e = within(10, uri, move || import_gltf(&path, &Budget::default()).unwrap_err());
        assert!(refused(&e), "{uri}: {e}");
        assert!(e.to_string().contains("not a regular file"), "{uri}: {e}");
    }
    // The file the caller names itself: /dev/zero, /dev/urandom and a FIFO, as glTF and as scene.
    for special in [PathBuf::from("/dev/zero"), PathBuf::from("/dev/urandom"), fifo.clone()] {
        let p = special.clone();
        let e = within(10, "import_gltf", move || import_gltf(&p, &Budget::default()).unwrap_err());
        assert!(e.to_string().contains("not a regular file"), "{}: {e}", special.display());
        let p = special.clone();
        let e = within(10, "load_scene", move || load_scene(&p).unwrap_err());
        assert!(e.to_string().contains("not a regular file"), "{}: {e}", special.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn data_uris_and_files_are_read_within_the_byte_cap() {
    let dir = scratch_dir("byte_cap");
    // The quad's buffer is 72 bytes: a byte budget of 64 refuses it as a data URI and as a file.
    let small = Budget { file_bytes: 64, ..Budget::default() };
    let j = quad_with_buffer_uri(&format!("data:application/octet-stream;base64,{}", base64::encode(&quad_bin())));
    let e = import_gltf_bytes(j.to_string().as_bytes(), None, Path::new("mem.gltf"), &small).unwrap_err();
    assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("file_bytes"), "the error names the limit: {e}");
    std::fs::write(dir.join("quad.bin"), quad_bin()).unwrap();
    let path = write_gltf(&dir, "scene.gltf", &quad_with_buffer_uri("quad.bin"));
    let e = import_gltf(&path, &small).unwrap_err();
    assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("file_bytes"), "{e}");
    // And the default budget reads it.
    assert_eq!(import_gltf(&path, &Budget::default()).unwrap().mesh.triangles.len(), 2);
    let _ = std::fs::remove_dir_all(&dir);
}

const CAMERA: &str = "[camera]\nposition = [0, 1, 3]\ntarget = [0, 0, 0]\nyfov_degrees = 45\n";

#[test]
fn scene_files_cannot_name_files_outside_their_directory() {
    let root = scratch_dir("scene_outside");
    let inner = root.join("inner");
    std::fs::create_dir_all(&inner).unwrap();
    std::fs::write(root.join("quad.bin"), quad_bin()).unwrap();
    write_gltf(&root, "quad.gltf", &quad_with_buffer_uri("quad.bin"));
    for file in ["../quad.gltf", "/etc/passwd", &root.join("quad.gltf").display().to_string()] {
        let text = format!("{CAMERA}[[object]]\nfile = \"{file}\"\n");
        let e = parse_scene(&text, &inner).expect_err(file);
        assert!(refused(&e), "{file}: {e}");
        let text = format!("{CAMERA}[environment]\ntype = \"latlong\"\nfile = \"{file}\"\n");
        let e = parse_scene(&text, &inner).expect_err(file);
        assert!(refused(&e), "environment {file}: {e}");
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// `nodes` nodes, each an instance of one mesh of `prims` primitives of `mode`.
fn many_instances(nodes: usize, prims: usize, mode: u32) -> serde_json::Value {
    let mut j = quad_with_buffer_uri(&format!("data:application/octet-stream;base64,{}", base64::encode(&quad_bin())));
    let prim = json!({ "attributes": { "POSITION": 0 }, "indices": 1, "mode": mode });
    j["meshes"] = json!([{ "primitives": vec![prim; prims] }]);
    j["nodes"] = json!(vec![json!({ "mesh": 0 }); nodes]);
    j["scenes"] = json!([{ "nodes": (0..nodes).collect::<Vec<_>>() }]);
    j
}

#[test]
fn skipped_primitives_are_charged_to_the_budget() {
    // 2000 nodes x 2000 line primitives: 4 million primitives that make no triangle, from a
    // file of 60 KB. Each must be counted before it is looked at.
    let j = many_instances(2000, 2000, 1);
    let e = within(20, "lines", move || {
        import_gltf_bytes(j.to_string().as_bytes(), None, Path::new("lines.gltf"), &Budget::default()).unwrap_err()
    });
    assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("primitives"), "the error names the limit: {e}");
}

#[test]
fn node_and_instance_counts_are_capped() {
    let j = many_instances(300, 1, 4);
    let bytes = j.to_string();
    let e = import_gltf_bytes(bytes.as_bytes(), None, Path::new("n.gltf"), &Budget { nodes: 100, ..Budget::default() })
        .unwrap_err();
    assert!(matches!(e, SceneError::TooLarge { .. }) && e.to_string().contains("nodes"), "{e}");
    let e = import_gltf_bytes(bytes.as_bytes(), None, Path::new("n.gltf"), &Budget { instances: 100, ..Budget::default() })
        .unwrap_err();
    assert!(matches!(e, SceneError::TooLarge { .. }) && e.to_string().contains("instances"), "{e}");
    assert_eq!(import_gltf_bytes(bytes.as_bytes(), None, Path::new("n.gltf"), &Budget::default()).unwrap().mesh.triangles.len(), 600);
    // Many scenes over many nodes, no default scene: each scene must not cost a pass over all
    // nodes (3000 scenes x 3000 nodes here).
    let mut j = many_instances(3000, 1, 4);
    j.as_object_mut().unwrap().remove("scene");
    j["scenes"] = json!(vec![json!({ "nodes": [0] }); 3000]);
    let e = within(20, "scenes", move || {
        import_gltf_bytes(j.to_string().as_bytes(), None, Path::new("s.gltf"), &Budget { nodes: 1000, ..Budget::default() })
            .unwrap_err()
    });
    assert!(e.to_string().contains("nodes"), "{e}");
}

#[test]
fn accessor_without_buffer_view_cannot_declare_millions_of_vertices() {
    // 32 million vertices from a file of a few hundred bytes: all zeros but one, set by a
    // sparse substitution (glTF requires a buffer view or a sparse part).
    let bin: Vec<u8> = 0u32.to_le_bytes().into_iter().chain([1.0f32, 0.0, 0.0].iter().flat_map(|f| f.to_le_bytes())).collect();
    let j = json!({
        "asset": { "version": "2.0" },
        "buffers": [{ "byteLength": 16, "uri": format!("data:application/octet-stream;base64,{}", base64::encode(&bin)) }],
        "bufferViews": [{ "buffer": 0, "byteOffset": 0, "byteLength": 4 }, { "buffer": 0, "byteOffset": 4, "byteLength": 12 }],
        "accessors": [{ "componentType": 5126, "count": 32_000_000, "type": "VEC3", "min": [0, 0, 0], "max": [1, 0, 0],
            "sparse": { "count": 1, "indices": { "bufferView": 0, "componentType": 5125 }, "values": { "bufferView": 1 } } }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0 } }] }],
        "nodes": [{ "mesh": 0 }],
        "scenes": [{ "nodes": [0] }],
        "scene": 0
    });
    let text = j.to_string();
    assert!(text.len() < 600, "{}", text.len());
    let e = within(10, "zero-filled", move || {
        import_gltf_bytes(text.as_bytes(), None, Path::new("zeros.gltf"), &Budget::default()).unwrap_err()
    });
    assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("zero_filled"), "the error names the limit: {e}");
}

#[test]
fn texture_budget_is_checked_from_the_header_before_decoding() {
    // A PNG header that claims 4000 x 4000 pixels with no pixel data after it: over a small
    // texel budget, it must be refused as too large from its header, not decoded (which would
    // fail later with a decoder error, after allocating).
    let png = png_without_pixels(4000, 4000);
    let mut j = quad_with_buffer_uri(&format!("data:application/octet-stream;base64,{}", base64::encode(&quad_bin())));
    j["images"] = json!([{ "uri": format!("data:image/png;base64,{}", base64::encode(&png)) }]);
    j["textures"] = json!([{ "source": 0 }]);
    j["materials"] = json!([{ "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 } } }]);
    j["meshes"][0]["primitives"][0]["material"] = json!(0);
    let small = Budget { texels: 1000, ..Budget::default() };
    let e = import_gltf_bytes(j.to_string().as_bytes(), None, Path::new("t.gltf"), &small).unwrap_err();
    assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("texels"), "{e}");
}

#[test]
fn strip_triangles_are_counted_before_they_are_built() {
    // A strip of 30 corners makes 28 triangles: over a budget of 10, refused from the count.
    let mut j = many_instances(1, 1, 5);
    let corners: Vec<u8> = (0..30u32).flat_map(|i| (i % 4).to_le_bytes()).collect();
    let mut bin = quad_bin();
    let offset = bin.len();
    bin.extend(&corners);
    j["buffers"][0] = json!({ "byteLength": bin.len(), "uri": format!("data:application/octet-stream;base64,{}", base64::encode(&bin)) });
    j["bufferViews"].as_array_mut().unwrap().push(json!({ "buffer": 0, "byteOffset": offset, "byteLength": corners.len() }));
    j["accessors"][1] = json!({ "bufferView": 2, "componentType": 5125, "count": 30, "type": "SCALAR" });
    let small = Budget { triangles: 10, ..Budget::default() };
    let e = import_gltf_bytes(j.to_string().as_bytes(), None, Path::new("strip.gltf"), &small).unwrap_err();
    assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("28 triangles"), "{e}");
}

#[test]
fn a_gltf_of_lines_only_is_an_error_in_a_scene() {
    let dir = scratch_dir("lines_only");
    write_gltf(&dir, "lines.gltf", &many_instances(1, 2, 1));
    let e = parse_scene(&format!("{CAMERA}[[object]]\nfile = \"lines.gltf\"\n"), &dir).unwrap_err();
    assert!(e.to_string().contains("no triangles"), "{e}");
    assert!(e.to_string().contains("2 primitives"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn absurd_finite_values_in_a_scene_file_are_refused() {
    let dir = scratch_dir("absurd");
    let obj = "[[object]]\nshape = \"box\"\n";
    for (camera_extra, rest, what) in [
        ("aperture_radius = 3e38\n", obj.to_string(), "aperture_radius"),
        ("focus_distance = 3e38\n", obj.to_string(), "focus_distance"),
        ("", format!("{obj}scale = 1e19\n"), "scale"),
        ("", format!("{obj}translate = [1e30, 0, 0]\n"), "translate"),
        ("", format!("{obj}material = {{ base_color = [3e38, 0, 0] }}\n"), "base_color"),
        ("", format!("{obj}material = {{ emission = [3e38, 0, 0] }}\n"), "emission"),
        ("", format!("{obj}material = {{ kind = \"glass\", ior = 3e38 }}\n"), "ior"),
        ("", "[[light]]\ndirection = [0, 1, 0]\ncolor = [3e38, 1, 1]\n".to_string(), "color"),
        ("", "ambient = [3e38, 0, 0]\n".to_string(), "ambient"),
    ] {
        let text = if rest.starts_with("ambient") { format!("{rest}{CAMERA}{camera_extra}") } else { format!("{CAMERA}{camera_extra}{rest}") };
        let e = parse_scene(&text, &dir).expect_err(what);
        assert!(e.to_string().contains(what), "{what}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
