//! TEMPORARY: CPU preview of bundled scenes (to be deleted).
#![cfg(test)]
use crate::bvh::Bvh;
use crate::scene::*;
use glam::{Vec2, Vec3, Vec4};

fn env(scene: &Scene, d: Vec3) -> Vec3 {
    match &scene.environment {
        Environment::Constant(c) => *c,
        Environment::Gradient { zenith, horizon, ground } => {
            if d.y < 0.0 { *ground } else { horizon.lerp(*zenith, d.y) }
        }
        Environment::LatLong { .. } => Vec3::splat(0.5),
    }
}

struct Ctx<'a> { scene: &'a Scene, bvh: Bvh, geom: Vec<[Vec3; 3]> }

impl Ctx<'_> {
    fn hit(&self, o: Vec3, d: Vec3) -> Option<(Vec3, Vec3, Vec2, &Material)> {
        let h = self.bvh.intersect(&self.geom, o, d, 1e-4, f32::INFINITY)?;
        let t = self.scene.triangles[self.bvh.order[h.tri as usize] as usize];
        let w = [1.0 - h.u - h.v, h.u, h.v];
        let mut n = Vec3::ZERO; let mut uv = Vec2::ZERO;
        for k in 0..3 {
            let vx = self.scene.vertices[t.v[k] as usize];
            n += Vec4::from(vx.normal_v).truncate() * w[k];
            uv += Vec2::new(vx.pos_u[3], vx.normal_v[3]) * w[k];
        }
        Some((o + d * h.t, n.normalize(), uv, &self.scene.materials[t.material as usize]))
    }
    fn albedo(&self, m: &Material, uv: Vec2) -> Vec3 {
        let mut c = Vec4::from(m.base_color).truncate();
        if m.base_color_texture != Material::NO_TEXTURE {
            let tex = &self.scene.textures[m.base_color_texture as usize];
            let x = ((uv.x.rem_euclid(1.0)) * tex.width as f32) as u32 % tex.width;
            let y = ((uv.y.rem_euclid(1.0)) * tex.height as f32) as u32 % tex.height;
            c *= Vec4::from(tex.texels[(y * tex.width + x) as usize]).truncate();
        }
        c
    }
    fn diffuse(&self, m: &Material, n: Vec3, uv: Vec3) -> Vec3 { let _ = (m, n, uv); Vec3::ZERO }
    fn shade_diffuse(&self, m: &Material, n: Vec3, uv: Vec2) -> Vec3 {
        let a = self.albedo(m, uv);
        let e = Vec4::from(m.emission).truncate();
        if m.kind() == MaterialKind::Unlit { return a + e; }
        let mut l = self.scene.ambient;
        for li in &self.scene.lights { l += li.color * n.dot(li.direction).max(0.0); }
        a * l + e
    }
    fn radiance(&self, o: Vec3, d: Vec3, depth: u32) -> Vec3 {
        let d = d.normalize();
        let Some((p, n, uv, m)) = self.hit(o, d) else { return env(self.scene, d) };
        match m.kind() {
            MaterialKind::Diffuse | MaterialKind::Unlit => self.shade_diffuse(m, n, uv),
            _ if depth > 0 => env(self.scene, d - 2.0 * d.dot(n) * n),
            MaterialKind::Mirror => self.albedo(m, uv) * self.radiance(p + n * 1e-3 * n.dot(-d).signum(), d - 2.0 * d.dot(n) * n, 1),
            MaterialKind::Refractor => {
                let (n, eta) = if d.dot(n) < 0.0 { (n, 1.0 / m.ior) } else { (-n, m.ior) };
                let c = -d.dot(n);
                let k = 1.0 - eta * eta * (1.0 - c * c);
                let r = if k < 0.0 { d + 2.0 * c * n } else { eta * d + (eta * c - k.sqrt()) * n };
                self.albedo(m, uv) * self.radiance(p + r * 1e-3, r, 1)
            }
        }
    }
}

#[test]
#[ignore]
fn preview_bundled_scenes() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes");
    for name in ["teapot_mirror", "sphere_mirror", "dragon_mirror", "water"] {
        let scene = load_scene(&dir.join(format!("{name}.toml"))).unwrap();
        let tris: Vec<[Vec3; 3]> = (0..scene.triangles.len()).map(|t| scene.triangle_positions(t)).collect();
        let bvh = Bvh::build(&tris);
        let geom = bvh.ordered_geometry(&tris);
        let ctx = Ctx { scene: &scene, bvh, geom };
        let (w, h) = (400usize, 300usize);
        let cam = scene.camera;
        let th = (cam.yfov * 0.5).tan();
        let right = cam.right();
        let fd = match cam.focus { Focus::Distance(d) => d, _ => 1.0 };
        let radius = cam.aperture.radius();
        let spp = 24;
        let mut px = vec![0u8; w * h * 3];
        for y in 0..h { for x in 0..w {
            let mut c = Vec3::ZERO;
            for s in 0..spp {
                let jx = ((s * 7 + 3) % spp) as f32 / spp as f32;
                let jy = (s as f32 + 0.5) / spp as f32;
                let dx = (2.0 * (x as f32 + jx) / w as f32 - 1.0) * th * w as f32 / h as f32;
                let dy = (1.0 - 2.0 * (y as f32 + jy) / h as f32) * th;
                let d = cam.forward + right * dx + up_of(&cam) * dy;
                let fp = cam.position + d * fd;
                let (r, phi) = ((s as f32 + 0.5) / spp as f32, (s as f32 * 2.399963));
                let lp = cam.position + (right * phi.cos() + cam.up * phi.sin()) * r.sqrt() * radius;
                c += ctx.radiance(lp, fp - lp, 0);
            }
            c /= spp as f32;
            let _ = ctx.diffuse(&scene.materials[0], Vec3::ZERO, Vec3::ZERO);
            for k in 0..3 {
                let v = c[k].clamp(0.0, 1.0);
                let s = if v <= 0.0031308 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 };
                px[(y * w + x) * 3 + k] = (s * 255.0 + 0.5) as u8;
            }
        }}
        let f = std::fs::File::create(format!("/tmp/preview/{name}.png")).unwrap();
        let mut e = png::Encoder::new(std::io::BufWriter::new(f), w as u32, h as u32);
        e.set_color(png::ColorType::Rgb);
        e.write_header().unwrap().write_image_data(&px).unwrap();
        eprintln!("{name}: {} tris, {} verts, {} materials, {} textures", scene.triangles.len(), scene.vertices.len(), scene.materials.len(), scene.textures.len());
    }
}
fn up_of(c: &Camera) -> Vec3 { c.up }
#[test]
#[ignore]
fn print_errors() {
    use crate::scene::test_util::Doc;
    use serde_json::json;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes");
    let cam = "[camera]\nposition = [0, 1, 3]\ntarget = [0, 0, 0]\nyfov_degrees = 45\n";
    for t in [
        format!("{cam}fov = 3"),
        format!("{cam}[[object]]\nshape = \"sphere\"\nradius = -1"),
        format!("{cam}[[object]]\nshape = \"cone\""),
        format!("{cam}[[object]]\nshape = \"box\"\nscale = \"big\""),
        format!("{cam}[[object]]\nfile = \"assets/none.glb\""),
        "[camera]\nposition = [0, 1, 3]\ntarget = [0, 0, 0]\nyfov_degrees = -4".into(),
        format!("{cam}{}", "[[light]]\ndirection=[0,1,0]\n".repeat(5)),
    ] {
        eprintln!("{}", parse_scene(&t, &dir).unwrap_err());
    }
    let p = std::path::Path::new("x.gltf");
    let b = mesh::Budget::default();
    let bytes = std::fs::read(dir.join("assets/teapot_classic_obj.glb")).unwrap();
    for cut in [10, 100, 1200, 50000] {
        eprintln!("{}", gltf_import::import_gltf_bytes(&bytes[..cut], None, std::path::Path::new("teapot.glb"), &b).unwrap_err());
    }
    let mut d = Doc::quad(); d.json["accessors"][0]["count"] = json!(4_000_000_000u64);
    eprintln!("{}", gltf_import::import_gltf_bytes(d.gltf_text().as_bytes(), None, p, &b).unwrap_err());
    let mut d = Doc::quad(); d.json["accessors"][1]["count"] = json!(600);
    eprintln!("{}", gltf_import::import_gltf_bytes(d.gltf_text().as_bytes(), None, p, &b).unwrap_err());
    let d = Doc::triangles(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[0, 1, 7]);
    eprintln!("{}", gltf_import::import_gltf_bytes(d.gltf_text().as_bytes(), None, p, &b).unwrap_err());
    let d = Doc::triangles(&[[0.0; 3], [f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]], &[0, 1, 2]);
    eprintln!("{}", gltf_import::import_gltf_bytes(d.gltf_text().as_bytes(), None, p, &b).unwrap_err());
    let mut d = Doc::quad(); d.json["nodes"] = json!([{ "children": [1] }, { "children": [0], "mesh": 0 }]);
    eprintln!("{}", gltf_import::import_gltf_bytes(d.gltf_text().as_bytes(), None, p, &b).unwrap_err());
    let mut d = Doc::quad(); d.json["nodes"][0]["mesh"] = json!(5);
    eprintln!("{}", gltf_import::import_gltf_bytes(d.gltf_text().as_bytes(), None, p, &b).unwrap_err());
    let mut d = Doc::quad(); d.json["buffers"][0]["uri"] = json!("quad.bin");
    std::fs::write("/tmp/preview/q.gltf", d.json.to_string()).unwrap();
    eprintln!("{}", gltf_import::import_gltf(std::path::Path::new("/tmp/preview/q.gltf"), &b).unwrap_err());
}
