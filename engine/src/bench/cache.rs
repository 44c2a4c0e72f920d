//! Reference renders cached on disk as linear EXR, so that a second bench run does not recompute
//! them.
//!
//! A reference image is keyed by a 128-bit FNV-1a hash of everything that decides its pixels:
//! the scene (the TOML text and the loaded geometry, materials, textures, camera, lights and
//! environment, so that an edited glTF asset misses too), the image size, lens samples, seed,
//! pixel filter, `all_diffuse`, the rays per submission, the engine version
//! (`CARGO_PKG_VERSION`), a hash of every embedded shader source
//! (`vk::shaders::GLSL_SOURCES`), and the device name and driver (devices may differ in the last
//! bits). The entry is `<dir>/<key>.exr` with `<dir>/<key>.json` beside it, which holds the
//! [`KeyDescription`]: a hit needs both, a matching description and an image of the right size;
//! anything else is a miss that renders the reference and rewrites the entry.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::image_io::{self, Image};
use crate::scene::{Environment, Scene};
use crate::settings::{PixelFilter, RenderSettings};
use crate::vk::DeviceInfo;

/// 128-bit FNV-1a: stable across Rust versions and platforms (unlike `DefaultHasher`).
#[derive(Clone)]
pub struct Fnv128(u128);

impl Default for Fnv128 {
    fn default() -> Self {
        Fnv128(0x6c62_272e_07bb_0142_62b8_2175_6295_c58d)
    }
}

impl Fnv128 {
    const PRIME: u128 = 0x0000_0000_0100_0000_0000_0000_0000_013b;
    /// Hashes `b` in.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        for &x in b {
            self.0 ^= x as u128;
            self.0 = self.0.wrapping_mul(Self::PRIME);
        }
        self
    }
    /// A length-prefixed field, so that ("ab", "c") and ("a", "bc") differ.
    pub fn field(&mut self, b: &[u8]) -> &mut Self {
        self.bytes(&(b.len() as u64).to_le_bytes()).bytes(b)
    }
    /// The hash as 32 hex digits.
    pub fn hex(&self) -> String {
        format!("{:032x}", self.0)
    }
}

/// Hash of the shader sources built into this binary.
pub fn shader_hash() -> String {
    let mut h = Fnv128::default();
    for (path, src) in crate::vk::shaders::GLSL_SOURCES {
        h.field(path.as_bytes()).field(src.as_bytes());
    }
    h.hex()
}

/// Hash of a scene: its file text and what loading made of it.
pub fn scene_hash(file_text: &str, scene: &Scene) -> String {
    let mut h = Fnv128::default();
    h.field(file_text.as_bytes());
    h.field(bytemuck::cast_slice(&scene.vertices));
    h.field(bytemuck::cast_slice(&scene.triangles));
    h.field(bytemuck::cast_slice(&scene.materials));
    for t in &scene.textures {
        h.field(&t.width.to_le_bytes()).field(&t.height.to_le_bytes()).field(bytemuck::cast_slice(&t.texels));
    }
    match &scene.environment {
        Environment::LatLong { width, height, texels, scale } => {
            h.field(&width.to_le_bytes()).field(&height.to_le_bytes()).field(bytemuck::cast_slice(texels)).field(&scale.to_le_bytes());
        }
        #[allow(unreachable_patterns)]
        other => {
            h.field(format!("{other:?}").as_bytes());
        }
    }
    h.field(format!("{:?}|{:?}|{:?}", scene.camera, scene.lights, scene.ambient).as_bytes());
    h.hex()
}

/// Everything a reference image depends on, written beside it in the cache.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyDescription {
    /// The scene's name (file stem).
    pub scene: String,
    /// Hash of the scene: its file text and what loading made of it.
    pub scene_hash: String,
    /// Width of the frame, pixels.
    pub width: u32,
    /// Height of the frame, pixels.
    pub height: u32,
    /// Lens samples per pixel.
    pub lens_samples: u32,
    /// The sampler's seed.
    pub seed: u32,
    /// Whether every specular material was rendered as diffuse.
    pub all_diffuse: bool,
    /// `refract` or `fresnel`.
    pub glass: String,
    /// `box` or `center`.
    pub pixel_filter: String,
    /// `RenderSettings::rays_per_submission` (it splits the submissions).
    pub rays_per_submission: u64,
    /// The engine's crate version.
    pub engine_version: String,
    /// Hash of the embedded shaders.
    pub shader_hash: String,
    /// The device's name.
    pub device: String,
    /// The device's driver.
    pub driver: String,
}

impl KeyDescription {
    /// The description of the reference a frame of `s` needs on `device`.
    pub fn new(scene: &str, scene_hash: &str, s: &RenderSettings, device: &DeviceInfo, shader_hash: &str) -> Self {
        KeyDescription {
            scene: scene.to_string(),
            scene_hash: scene_hash.to_string(),
            width: s.width,
            height: s.height,
            lens_samples: s.lens_samples,
            seed: s.seed,
            all_diffuse: s.all_diffuse,
            glass: s.glass.name().to_string(),
            pixel_filter: match s.pixel_filter {
                PixelFilter::Box => "box".into(),
                PixelFilter::Center => "center".into(),
            },
            rays_per_submission: s.rays_per_submission,
            engine_version: env!("CARGO_PKG_VERSION").to_string(),
            shader_hash: shader_hash.to_string(),
            device: device.name.clone(),
            driver: device.driver.clone(),
        }
    }

    /// The cache key: 32 hex digits.
    pub fn key(&self) -> String {
        let mut h = Fnv128::default();
        h.field(b"dofray-bench-reference/1");
        h.field(serde_json::to_string(self).expect("serialisable").as_bytes());
        h.hex()
    }
}

/// How one reference of a run was found (`report.json`'s `cache.entries`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CacheEntry {
    /// The cache key (`KeyDescription::key`).
    pub key: String,
    /// `hit`: read from the cache; `miss`: rendered (by a timed reference case of the run, or on
    /// its own) and written to the cache.
    pub status: String,
    /// The reference's EXR file.
    pub file: String,
    /// What the key hashes.
    #[serde(flatten)]
    pub description: KeyDescription,
}

/// The cache of one run: each distinct key is looked up on disk once (one hit or one miss), and
/// then kept in memory.
pub struct ReferenceCache {
    dir: PathBuf,
    memo: HashMap<String, Image>,
    seen: HashSet<String>,
    /// References found on disk in this run.
    pub hits: u32,
    /// References rendered and written in this run.
    pub misses: u32,
    /// One per distinct reference looked up.
    pub entries: Vec<CacheEntry>,
}

impl ReferenceCache {
    /// The cache in `dir`, created if missing.
    pub fn new(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| Error::Output { path: dir.display().to_string(), message: e.to_string() })?;
        Ok(ReferenceCache { dir: dir.to_path_buf(), memo: HashMap::new(), seen: HashSet::new(), hits: 0, misses: 0, entries: Vec::new() })
    }

    /// The cache's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn paths(&self, key: &str) -> (PathBuf, PathBuf) {
        (self.dir.join(format!("{key}.exr")), self.dir.join(format!("{key}.json")))
    }

    /// Reads an entry from disk when its description matches and its image has the right size.
    fn read(&self, desc: &KeyDescription) -> Option<Image> {
        let (exr, json) = self.paths(&desc.key());
        let stored: KeyDescription = serde_json::from_str(&std::fs::read_to_string(json).ok()?).ok()?;
        if &stored != desc {
            return None;
        }
        let img = image_io::read_exr(&exr).ok()?;
        (img.width == desc.width && img.height == desc.height && img.pixels.len() == (desc.width * desc.height) as usize).then_some(img)
    }

    fn write(&self, desc: &KeyDescription, img: &Image) -> Result<()> {
        let key = desc.key();
        let (exr, json) = self.paths(&key);
        // Written under temporary names and renamed, so that an interrupted run leaves no entry
        // that a later one would take for whole.
        let tmp_exr = self.dir.join(format!("{key}.tmp.exr"));
        image_io::write_exr_image(&tmp_exr, img)?;
        let out_err = |p: &Path, e: std::io::Error| Error::Output { path: p.display().to_string(), message: e.to_string() };
        std::fs::rename(&tmp_exr, &exr).map_err(|e| out_err(&exr, e))?;
        let text = serde_json::to_string_pretty(desc).expect("serialisable");
        let tmp_json = self.dir.join(format!("{key}.tmp.json"));
        std::fs::write(&tmp_json, text).map_err(|e| out_err(&tmp_json, e))?;
        std::fs::rename(&tmp_json, &json).map_err(|e| out_err(&json, e))
    }

    fn record(&mut self, desc: &KeyDescription, hit: bool) {
        let key = desc.key();
        if hit {
            self.hits += 1;
        } else {
            self.misses += 1;
        }
        let file = self.paths(&key).0.display().to_string();
        self.entries.push(CacheEntry { key: key.clone(), status: if hit { "hit" } else { "miss" }.into(), file, description: desc.clone() });
        self.seen.insert(key);
    }

    /// The reference image for `desc`: from memory, from disk (a hit), or from `render` (a miss;
    /// the result is written to the cache).
    pub fn get_or_render(&mut self, desc: &KeyDescription, render: impl FnOnce() -> Result<Image>) -> Result<Image> {
        let key = desc.key();
        if let Some(img) = self.memo.get(&key) {
            return Ok(img.clone());
        }
        let img = match (!self.seen.contains(&key)).then(|| self.read(desc)).flatten() {
            Some(img) => {
                self.record(desc, true);
                img
            }
            None => {
                let img = render()?;
                self.write(desc, &img)?;
                if !self.seen.contains(&key) {
                    self.record(desc, false);
                }
                img
            }
        };
        self.memo.insert(key, img.clone());
        Ok(img)
    }

    /// Offers an image that a timed reference case rendered: a hit when the cache holds it
    /// already, else a miss that stores it (so that the layered cases need not render it again).
    pub fn offer(&mut self, desc: &KeyDescription, img: &Image) -> Result<()> {
        self.get_or_render(desc, || Ok(img.clone())).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv128_known_value() {
        // FNV-1a 128 of "a" (from the reference test vectors).
        let mut h = Fnv128::default();
        h.bytes(b"a");
        assert_eq!(h.hex(), "d228cb696f1a8caf78912b704e4a8964");
        let (mut a, mut b) = (Fnv128::default(), Fnv128::default());
        a.field(b"ab").field(b"c");
        b.field(b"a").field(b"bc");
        assert_ne!(a.hex(), b.hex());
    }

    fn desc(seed: u32) -> KeyDescription {
        let device = DeviceInfo {
            index: 0,
            name: "test device".into(),
            kind: "cpu".into(),
            driver: "test driver".into(),
            api_version: "1.3.0".into(),
            unsupported: None,
        };
        let s = RenderSettings { width: 4, height: 3, lens_samples: 2, seed, ..RenderSettings::default() };
        KeyDescription::new("scene", "0123", &s, &device, &shader_hash())
    }

    #[test]
    fn hit_after_miss_and_miss_on_change() {
        let dir = std::env::temp_dir().join(format!("dofray-bench-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let img = Image { width: 4, height: 3, pixels: (0..12).map(|i| [i as f32, 0.5, -1.0]).collect() };
        let mut renders = 0;
        let mut c = ReferenceCache::new(&dir).unwrap();
        let a = c.get_or_render(&desc(0), || { renders += 1; Ok(img.clone()) }).unwrap();
        let b = c.get_or_render(&desc(0), || { renders += 1; Ok(img.clone()) }).unwrap();
        assert_eq!((a == img, b == img, renders, c.hits, c.misses), (true, true, 1, 0, 1));

        let mut c = ReferenceCache::new(&dir).unwrap();
        let a = c.get_or_render(&desc(0), || { renders += 1; Ok(img.clone()) }).unwrap();
        assert_eq!((a == img, renders, c.hits, c.misses), (true, 1, 1, 0), "read back from disk, bit for bit");
        c.get_or_render(&desc(1), || { renders += 1; Ok(img.clone()) }).unwrap();
        assert_eq!((renders, c.hits, c.misses), (2, 1, 1), "another seed misses");
        assert_ne!(desc(0).key(), desc(1).key());

        // A description on disk that does not match (e.g. a hash collision, an edited file) misses.
        let json = dir.join(format!("{}.json", desc(0).key()));
        std::fs::write(&json, serde_json::to_string(&desc(5)).unwrap()).unwrap();
        let mut c = ReferenceCache::new(&dir).unwrap();
        c.get_or_render(&desc(0), || { renders += 1; Ok(img.clone()) }).unwrap();
        assert_eq!((renders, c.hits, c.misses), (3, 0, 1));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
