//! Writes the fuzzers' seed corpora and fixture files under tools/fuzz/seeds/: the bundled
//! scenes and the smallest bundled glTF asset, small well-formed files of each format, and
//! hand-made hostile ones (URIs out of the directory, a FIFO, /dev/zero, lines only, a sparse
//! accessor of 32 million zeros, node cycles, a PNG header without pixels, an EXR header that
//! claims a billion pixels, absurd scene values). Run from the repository root:
//! `cargo run --manifest-path tools/fuzz/Cargo.toml --no-default-features --bin make_seeds`.

use std::path::Path;

fn write(dir: &Path, name: &str, bytes: &[u8]) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join(name), bytes).unwrap();
}

fn quad_bin() -> Vec<u8> {
    let p = [[0.0f32, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 0.0, 0.0]];
    let uv = [[0.0f32, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]];
    let mut b: Vec<u8> = p.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
    b.extend([0u32, 1, 2, 0, 2, 3].iter().flat_map(|i| i.to_le_bytes()));
    b.extend(uv.iter().flatten().flat_map(|f| f.to_le_bytes()));
    b
}

/// A quad glTF: buffer at `buffer_uri`, the base colour texture at `image_uri` if given;
/// `mode` of its primitive (4: triangles, 1: lines).
fn quad_gltf(buffer_uri: &str, image_uri: Option<&str>, mode: u32) -> String {
    let (material, images) = match image_uri {
        Some(uri) => (
            r#","material": 0"#.to_string(),
            format!(
                r#","images": [{{"uri": "{uri}"}}], "textures": [{{"source": 0}}], "materials": [{{"pbrMetallicRoughness": {{"baseColorTexture": {{"index": 0}}}}}}]"#
            ),
        ),
        None => (String::new(), String::new()),
    };
    format!(
        r#"{{"asset": {{"version": "2.0"}}, "buffers": [{{"byteLength": 104, "uri": "{buffer_uri}"}}],
"bufferViews": [{{"buffer": 0, "byteOffset": 0, "byteLength": 48}}, {{"buffer": 0, "byteOffset": 48, "byteLength": 24}}, {{"buffer": 0, "byteOffset": 72, "byteLength": 32}}],
"accessors": [{{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 0, 1]}},
 {{"bufferView": 1, "componentType": 5125, "count": 6, "type": "SCALAR"}}, {{"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC2"}}],
"meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0, "TEXCOORD_0": 2}}, "indices": 1, "mode": {mode}{material}}}]}}],
"nodes": [{{"mesh": 0, "children": [1]}}, {{"camera": 0, "translation": [0, 1, 3]}}], "cameras": [{{"type": "perspective", "perspective": {{"yfov": 0.8, "znear": 0.1}}}}],
"scenes": [{{"nodes": [0]}}], "scene": 0{images}}}"#
    )
}

fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    j.resize(j.len().next_multiple_of(4), b' ');
    let mut b = bin.to_vec();
    b.resize(b.len().next_multiple_of(4), 0);
    let total = 12 + 8 + j.len() + 8 + b.len();
    let mut out = b"glTF".to_vec();
    for w in [2u32, total as u32, j.len() as u32] {
        out.extend(w.to_le_bytes());
    }
    out.extend(b"JSON");
    out.extend(&j);
    out.extend((b.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(&b);
    out
}

fn png(w: u32, h: u32) -> Vec<u8> {
    let img = image::RgbaImage::from_fn(w, h, |x, y| image::Rgba([(x * 16) as u8, (y * 16) as u8, 128, 255]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn jpeg(w: u32, h: u32) -> Vec<u8> {
    let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 16) as u8, (y * 16) as u8, 64]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
    out.into_inner()
}

fn exr_bytes(w: usize, h: usize) -> Vec<u8> {
    use exr::prelude::*;
    let image = Image::from_channels(
        (w, h),
        SpecificChannels::rgba(|p: Vec2<usize>| (p.x() as f32, p.y() as f32, 0.5f32, 1.0f32)),
    );
    let mut out = std::io::Cursor::new(Vec::new());
    image.write().to_buffered(&mut out).unwrap();
    out.into_inner()
}

fn main() {
    let root = Path::new("tools/fuzz/seeds");
    let bin = quad_bin();
    let fixture = root.join("fixture");
    write(&fixture, "quad.bin", &bin);
    write(&fixture, "quad.gltf", quad_gltf("quad.bin", Some("tex.png"), 4).as_bytes());
    write(&fixture, "tex.png", &png(16, 16));
    write(&fixture, "tex.jpg", &jpeg(16, 16));
    write(&fixture, "sky.exr", &exr_bytes(8, 4));

    // glTF / GLB.
    let g = root.join("gltf_import");
    let data = format!("data:application/octet-stream;base64,{}", base64::encode(&bin));
    write(&g, "quad_data_uri.gltf", quad_gltf(&data, None, 4).as_bytes());
    write(&g, "quad_external.gltf", quad_gltf("quad.bin", Some("tex.jpg"), 4).as_bytes());
    write(&g, "quad_png.gltf", quad_gltf("sub/quad.bin", Some("tex.png"), 4).as_bytes());
    let png_uri = format!("data:image/png;base64,{}", base64::encode(&png(4, 4)));
    write(&g, "quad_data_png.gltf", quad_gltf(&data, Some(&png_uri), 4).as_bytes());
    write(&g, "quad.glb", &glb(&quad_gltf("", None, 4).replace(r#", "uri": """#, ""), &bin));
    write(&g, "teapot_classic_obj.glb", &std::fs::read("scenes/assets/teapot_classic_obj.glb").unwrap());
    for (name, uri) in [
        ("uri_absolute.gltf", "/etc/passwd"),
        ("uri_dotdot.gltf", "../outside.bin"),
        ("uri_percent.gltf", "%2E%2E%2Foutside.bin"),
        ("uri_dev_zero.gltf", "/dev/zero"),
        ("uri_link_zero.gltf", "zero.bin"),
        ("uri_link_out.gltf", "out.bin"),
        ("uri_fifo.gltf", "fifo.bin"),
        ("uri_directory.gltf", "sub"),
        ("uri_http.gltf", "http://example.invalid/quad.bin"),
    ] {
        write(&g, name, quad_gltf(uri, None, 4).as_bytes());
    }
    write(&g, "image_fifo.gltf", quad_gltf("quad.bin", Some("fifo.bin"), 4).as_bytes());
    write(&g, "lines_only.gltf", quad_gltf("quad.bin", None, 1).as_bytes());
    write(&g, "strip.gltf", quad_gltf("quad.bin", None, 5).as_bytes());
    write(&g, "cycle.gltf", quad_gltf("quad.bin", None, 4).replace(r#"{"camera": 0, "translation": [0, 1, 3]}"#, r#"{"children": [0]}"#).as_bytes());
    let sparse = base64::encode(&[0u8, 0, 0, 0, 0, 0, 128, 63, 0, 0, 0, 0, 0, 0, 0, 0]);
    write(
        &g,
        "sparse_32m.gltf",
        format!(
            r#"{{"asset": {{"version": "2.0"}}, "buffers": [{{"byteLength": 16, "uri": "data:application/octet-stream;base64,{sparse}"}}],
"bufferViews": [{{"buffer": 0, "byteOffset": 0, "byteLength": 4}}, {{"buffer": 0, "byteOffset": 4, "byteLength": 12}}],
"accessors": [{{"componentType": 5126, "count": 32000000, "type": "VEC3", "min": [0, 0, 0], "max": [1, 0, 0],
 "sparse": {{"count": 1, "indices": {{"bufferView": 0, "componentType": 5125}}, "values": {{"bufferView": 1}}}}}}],
"meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}}}]}}], "nodes": [{{"mesh": 0}}], "scenes": [{{"nodes": [0]}}], "scene": 0}}"#
        )
        .as_bytes(),
    );

    // Images as the importer decodes them.
    let i = root.join("image_decode");
    write(&i, "tex.png", &png(16, 16));
    write(&i, "tex.jpg", &jpeg(16, 16));
    write(&i, "one.png", &png(1, 1));
    let mut header_only = png(16, 16);
    header_only[16..24].copy_from_slice(&[0, 0, 0x0f, 0xa0, 0, 0, 0x0f, 0xa0]); // 4000 x 4000
    write(&i, "claims_4000x4000.png", &header_only[..60.min(header_only.len())]);

    // EXR as compare and the environment loader read it.
    let e = root.join("exr_compare");
    write(&e, "sky.exr", &exr_bytes(8, 4));
    write(&e, "rgba_3x5.exr", &exr_bytes(3, 5));
    let mut huge = exr_bytes(8, 4);
    let key = b"dataWindow\0box2i\0";
    if let Some(at) = huge.windows(key.len()).position(|w| w == key) {
        let v = at + key.len() + 4; // after the attribute size
        huge[v + 8..v + 12].copy_from_slice(&1_000_000i32.to_le_bytes());
        huge[v + 12..v + 16].copy_from_slice(&1_000_000i32.to_le_bytes());
    }
    write(&e, "claims_1e12_pixels.exr", &huge);
    let full = exr_bytes(8, 4);
    write(&e, "truncated.exr", &full[..full.len() / 2]);

    // Scene files.
    let t = root.join("scene_toml");
    for entry in std::fs::read_dir("scenes").unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            write(&t, p.file_name().unwrap().to_str().unwrap(), &std::fs::read(&p).unwrap());
        }
    }
    let camera = "[camera]\nposition = [0, 1, 3]\ntarget = [0, 0, 0]\nyfov_degrees = 45\naperture_radius = 0.02\n";
    for (name, body) in [
        ("quad.toml", "[[object]]\nfile = \"quad.gltf\"\nscale = 2\nmaterial = { kind = \"mirror\" }\n[environment]\ntype = \"latlong\"\nfile = \"sky.exr\"\n"),
        ("shapes.toml", "[[object]]\nshape = \"sphere\"\nradius = 0.5\n[[object]]\nshape = \"heightfield\"\nsubdivisions = 8\nmaterial = { kind = \"glass\", ior = 1.33, checker = { squares = 4 } }\n[[light]]\ndirection = [0, 1, 0]\n"),
        ("outside.toml", "[[object]]\nfile = \"../outside.bin\"\n"),
        ("absolute.toml", "[[object]]\nfile = \"/etc/passwd\"\n"),
        ("fifo.toml", "[[object]]\nfile = \"fifo.bin\"\n"),
        ("zero.toml", "[environment]\ntype = \"latlong\"\nfile = \"zero.bin\"\n"),
        ("absurd.toml", "[[object]]\nshape = \"box\"\nscale = 1e19\nmaterial = { emission = [3e38, 0, 0] }\n"),
        ("too_many.toml", "[[object]]\nshape = \"heightfield\"\nsubdivisions = 4096\n"),
    ] {
        write(&t, name, format!("{camera}{body}").as_bytes());
    }
    write(&t, "gltf_camera.toml", b"[camera]\ngltf_camera = { object = 0 }\nfocus_distance = 3\n[[object]]\nfile = \"quad.gltf\"\n");
    println!("wrote seeds under {}", root.display());
}
