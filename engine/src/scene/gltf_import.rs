//! glTF 2.0 import (`.gltf` with external or data-URI buffers, and binary `.glb`).
//!
//! Place in the frame: upstream of everything. The scene file (`file`) calls [`import_gltf`] for
//! each `file = "..."` object; an application that hands over a glTF directly can call it too.
//! The result is flat triangle soup in the file's world space (every mesh instance baked with its
//! node's world transform), the materials mapped to the shading model of engine/ARCHITECTURE.md, base colour
//! textures decoded to linear RGBA f32, and the file's cameras.
//!
//! What is read:
//! - The default scene's node trees (every scene when there is no default; every root node when
//!   the file has no scenes at all), world transform = parent x local (TRS or matrix).
//! - Primitives of mode TRIANGLES; TRIANGLE_STRIP and TRIANGLE_FAN are converted to triangle
//!   lists. POINTS and LINES* primitives have no surface to render: they are skipped without an
//!   error and counted in [`ImportedGltf::skipped_primitives`]. A primitive without POSITION is
//!   skipped too, as the glTF specification recommends.
//! - POSITION, NORMAL (area-weighted smooth normals are computed when absent, and replace
//!   zero-length ones), and the TEXCOORD set that the base colour texture names (TEXCOORD_0 by
//!   default; KHR_texture_transform's `texCoord` overrides it). The base colour texture's
//!   KHR_texture_transform is baked into the texture coordinates of each instance:
//!   uv' = T R S uv, the UVs turned counter-clockwise by r in glTF's texture space (v down), that
//!   is u' = cos r u + sin r v, v' = -sin r u + cos r v before the offset, as three.js and
//!   CesiumJS apply it (the spec's sample mat3(cos, sin, 0, -sin, cos, 0, 0, 0, 1) read row by
//!   row); exact: the map is affine, so it commutes with the barycentric interpolation. Any component type, normalised or not (KHR_mesh_quantization-style data reads
//!   too), interleaved views and sparse accessors.
//! - Materials: KHR_materials_unlit -> Unlit (it overrides everything else, as the extension
//!   says); metallic >= 0.9 and roughness <= 0.1 -> Mirror; KHR_materials_transmission factor > 0
//!   -> Refractor with KHR_materials_ior (1.5 by default); otherwise Diffuse. A refractor with
//!   KHR_materials_volume of positive thicknessFactor is a volume: its absorption coefficient is
//!   -ln(attenuationColor) / attenuationDistance (0 for the default, infinite, distance; in the
//!   file's units, and a scene file's object scale scales it with the object); one without the
//!   extension, or of zero thickness, is thin-walled (`Material::FLAG_THIN`: straight through,
//!   tinted by the base colour). Base colour = factor x texture (sRGB decoded to linear);
//!   emission = emissive factor x KHR_materials_emissive_strength. alphaMode MASK is a cut-out
//!   at alphaCutoff (`Material::FLAG_ALPHA_MASK`), BLEND is approximated as thin transmission by
//!   alpha (`Material::FLAG_ALPHA_BLEND`); the reference tracer honours both, the layered one
//!   draws such surfaces opaque. A primitive without a material gets glTF's default (white,
//!   diffuse).
//!
//! What is not: skins and morph targets (the bind pose is used), emissive/normal/occlusion/
//! metallic-roughness/transmission/thickness textures (thickness enters only as zero or not),
//! texture samplers (the engine's own filtering applies), animations, orthographic cameras
//! (listed, but a scene file cannot use one), compressed geometry extensions (refused by the
//! validator as unsupported).
//!
//! Hostile input: the file is validated by the gltf crate (JSON structure and cross-references),
//! and then everything that crate does not check is checked here before it is read or allocated:
//! the GLB header against the file length, buffer lengths against their declared byteLength,
//! every buffer view against its buffer, every accessor (offset, stride, count, sparse parts)
//! against its view, counts against the scene [`Budget`], every vertex index against the vertex
//! count, every value for NaN/infinity, and the node graph for cycles and shared children (glTF
//! requires disjoint trees). The accessor reader is our own, not the crate's, because the crate's
//! reader slices without bounds checks. As a last line of defence the whole import runs under
//! `catch_unwind`, turning any panic left in third-party code into a [`SceneError::Gltf`].
//!
//! Files and URIs: only regular files inside the directory of the glTF file are read (after
//! following symbolic links; `super::files`), `data:` URIs are decoded only within the byte
//! budget, and every read stops at the byte budget whatever length the OS reports. Every count
//! (bytes, nodes visited, mesh instances, primitives looked at, accessor elements, zero-filled
//! elements, triangles, vertices, texels from the image header) is charged to the [`Budget`]
//! before the work it causes; each refusal names the `Budget` field that would have to be
//! raised.

use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use glam::{Mat4, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;

use super::error::SceneError;
use super::files::{read_capped, read_file, resolve_inside, ReadError, ResolveError};
use super::mesh::{over_budget, smooth_normals, vertex, Budget, MeshData};
use super::textures::decode_base_color;
use super::{Material, MaterialKind, Triangle};
/// Deepest node nesting accepted (real files rarely exceed 20).
pub const MAX_NODE_DEPTH: usize = 256;

/// A camera node of a glTF file.
#[derive(Clone, Debug, PartialEq)]
pub struct GltfCamera {
    /// The node's name, else the camera's name.
    pub name: Option<String>,
    /// Index of the node in the file.
    pub node: usize,
    /// The node's world transform: the camera sits at its origin and looks down its -Z, with +Y
    /// up (glTF convention).
    pub world: Mat4,
    /// Vertical field of view, radians; `None` for an orthographic camera.
    pub yfov: Option<f32>,
    /// Width over height, where the file gives it.
    pub aspect_ratio: Option<f32>,
}

impl GltfCamera {
    /// Position, unit forward (-Z) and unit up (+Y, orthogonalised) in world space.
    pub fn frame(&self) -> (Vec3, Vec3, Vec3) {
        let position = self.world.transform_point3(Vec3::ZERO);
        let forward = self.world.transform_vector3(Vec3::NEG_Z).normalize_or_zero();
        let up = self.world.transform_vector3(Vec3::Y);
        let up = (up - forward * up.dot(forward)).normalize_or_zero();
        (position, forward, up)
    }
}

/// What [`import_gltf`] returns.
#[derive(Clone, Debug, Default)]
pub struct ImportedGltf {
    /// World-space geometry (the file's own node transforms applied).
    pub mesh: MeshData,
    /// Camera nodes, in traversal order.
    pub cameras: Vec<GltfCamera>,
    /// Primitives skipped because they have no surface (points, lines) or no positions.
    pub skipped_primitives: usize,
}

/// Imports a `.gltf` or `.glb` file; external buffers and images are resolved relative to its
/// directory. `budget` is what the scene may still hold: counts over it are refused with
/// [`SceneError::TooLarge`] before anything is allocated for them.
pub fn import_gltf(path: &Path, budget: &Budget) -> Result<ImportedGltf, SceneError> {
    import_gltf_charged(path, &mut budget.clone())
}

/// [`import_gltf`], charging what the file used to `budget` (the scene loader's running total).
pub fn import_gltf_charged(path: &Path, budget: &mut Budget) -> Result<ImportedGltf, SceneError> {
    let bytes = read_file(path, budget)?;
    let base = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    import_bytes_charged(&bytes, Some(base), path, budget)
}

/// Imports glTF or GLB bytes. External files are resolved relative to `base_dir`; with `None`,
/// only embedded (GLB or data-URI) buffers and images are allowed. `path` names the file in
/// errors.
pub fn import_gltf_bytes(
    bytes: &[u8],
    base_dir: Option<&Path>,
    path: &Path,
    budget: &Budget,
) -> Result<ImportedGltf, SceneError> {
    import_bytes_charged(bytes, base_dir, path, &mut budget.clone())
}

fn import_bytes_charged(
    bytes: &[u8],
    base_dir: Option<&Path>,
    path: &Path,
    budget: &mut Budget,
) -> Result<ImportedGltf, SceneError> {
    match catch_unwind(AssertUnwindSafe(|| run_import(bytes, base_dir, path, *budget))) {
        Ok(result) => result.map(|(out, left)| {
            *budget = left;
            out
        }),
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(SceneError::Gltf {
                path: path.to_owned(),
                message: format!("the importer panicked on malformed input: {what}"),
            })
        }
    }
}

/// Local geometry of one primitive, shared by every node that instances its mesh.
struct Primitive {
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    uvs: Vec<[f32; 2]>,
    triangles: Vec<[u32; 3]>,
}

struct Importer<'a> {
    path: &'a Path,
    base_dir: Option<&'a Path>,
    doc: &'a gltf::Document,
    /// The document's nodes, meshes, materials and images by index: the gltf crate's iterators
    /// find element i in O(i), which over a hostile file's million nodes is quadratic.
    nodes: Vec<gltf::Node<'a>>,
    meshes: Vec<gltf::Mesh<'a>>,
    doc_materials: Vec<gltf::Material<'a>>,
    images: Vec<gltf::Image<'a>>,
    buffers: Vec<Vec<u8>>,
    budget: Budget,
    out: ImportedGltf,
    /// glTF material index (None: the default material) -> output material index.
    materials: HashMap<Option<usize>, u32>,
    /// glTF image index -> output texture index.
    textures: HashMap<usize, u32>,
    primitives: HashMap<(usize, usize, u32), Rc<Primitive>>,
}

fn run_import(
    bytes: &[u8],
    base_dir: Option<&Path>,
    path: &Path,
    budget: Budget,
) -> Result<(ImportedGltf, Budget), SceneError> {
    let gltf_err = |message: String| SceneError::Gltf { path: path.to_owned(), message };
    if bytes.starts_with(b"glTF") {
        check_glb_header(bytes).map_err(gltf_err)?;
    }
    let gltf::Gltf { document, blob } =
        gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| map_gltf_error(e, path))?;
    validate(&document, path)?;
    let mut importer = Importer {
        path,
        base_dir,
        doc: &document,
        nodes: document.nodes().collect(),
        meshes: document.meshes().collect(),
        doc_materials: document.materials().collect(),
        images: document.images().collect(),
        buffers: Vec::new(),
        budget,
        out: ImportedGltf::default(),
        materials: HashMap::new(),
        textures: HashMap::new(),
        primitives: HashMap::new(),
    };
    importer.load_buffers(blob)?;
    importer.check_views()?;
    importer.walk_nodes()?;
    Ok((importer.out, importer.budget))
}

impl<'a> Importer<'a> {
    fn gltf_err(&self, message: String) -> SceneError {
        SceneError::Gltf { path: self.path.to_owned(), message }
    }

    fn too_large(&self, message: String) -> SceneError {
        SceneError::TooLarge { path: self.path.to_owned(), message }
    }

    /// Takes `n` from the budget's `field`, or a [`SceneError::TooLarge`] naming it.
    fn take(&mut self, field: &'static str, n: usize, what: &str) -> Result<(), SceneError> {
        let path = self.path;
        self.budget.take(field, n, what).map_err(|message| SceneError::TooLarge { path: path.to_owned(), message })
    }

    /// The bytes a buffer or image URI names: a base64 `data:` URI, or a relative path
    /// (percent-decoded) inside the glTF's directory. Other schemes (http:, file:, ...) are
    /// refused. Charged to the byte budget; decoded or read only within it.
    fn read_uri(&mut self, uri: &str) -> Result<Vec<u8>, UriError> {
        if let Some(rest) = uri.strip_prefix("data:") {
            let Some((_, data)) = rest.split_once(";base64,") else {
                return Err(UriError::Unsupported("data URI without base64 encoding".into()));
            };
            // 4 characters make 3 bytes: refused from the length, before decoding.
            let decoded = data.len() / 4 * 3 + 2;
            if decoded.min(data.len()) > self.budget.file_bytes {
                return Err(UriError::TooLarge(over_budget(
                    "a data URI of about that many bytes",
                    decoded,
                    self.budget.file_bytes,
                    "file_bytes",
                )));
            }
            let bytes = base64_decode(data).ok_or_else(|| UriError::Invalid("malformed base64 in data URI".into()))?;
            if bytes.len() > self.budget.file_bytes {
                return Err(UriError::TooLarge(over_budget("a data URI", bytes.len(), self.budget.file_bytes, "file_bytes")));
            }
            self.budget.file_bytes -= bytes.len();
            return Ok(bytes);
        }
        // A scheme is letters, digits, '+', '-', '.' before the first ':' (RFC 3986).
        if let Some((scheme, _)) = uri.split_once(':') {
            if !scheme.is_empty() && scheme.chars().all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c)) {
                return Err(UriError::Unsupported(format!("URI scheme '{scheme}:' (only relative paths and data URIs)")));
            }
        }
        let Some(base) = self.base_dir else {
            return Err(UriError::Unsupported(format!("external file '{uri}' with no directory to resolve it in")));
        };
        let rel = percent_decode(uri)
            .ok_or_else(|| UriError::Invalid(format!("malformed percent-encoding in URI '{uri}'")))?;
        let file = match resolve_inside(base, &rel) {
            Ok(f) => f,
            Err(ResolveError::Refused(m)) => return Err(UriError::Forbidden(m)),
            Err(ResolveError::Io(f, e)) => return Err(UriError::Io(f, e)),
        };
        let cap = self.budget.file_bytes;
        let bytes = read_capped(&file, cap as u64).map_err(|e| match e {
            ReadError::Io(e) => UriError::Io(file.clone(), e),
            e @ ReadError::NotRegular(_) => UriError::Forbidden(format!("{}: {e}", file.display())),
            ReadError::TooLarge(_) => UriError::TooLarge(over_budget(&file.display().to_string(), cap + 1, cap, "file_bytes")),
        })?;
        self.budget.file_bytes -= bytes.len();
        Ok(bytes)
    }

    /// The error for a URI that could not be read, naming the URI and what holds it.
    /// `buffer`: the buffer's index, for a buffer's URI (a missing file is a missing buffer).
    fn uri_error(&self, e: UriError, uri: &str, what: &str, buffer: Option<usize>) -> SceneError {
        let path = self.path.to_owned();
        // A data URI is named by its start only.
        let shown: String =
            if uri.starts_with("data:") { format!("{}...", uri.chars().take(40).collect::<String>()) } else { uri.to_owned() };
        match e {
            UriError::Io(file, source) => match buffer {
                Some(buffer) => SceneError::MissingBuffer { path, buffer, message: format!("cannot read {}: {source}", file.display()) },
                None => SceneError::Io { path: file, source },
            },
            UriError::Forbidden(m) => SceneError::Forbidden { path, uri: shown, message: format!("{what}: {m}") },
            UriError::TooLarge(m) => SceneError::TooLarge { path, message: format!("{what} ({shown}): {m}") },
            UriError::Unsupported(m) => SceneError::Unsupported { path, message: format!("{what}: {m}") },
            UriError::Invalid(m) => SceneError::Gltf { path, message: format!("{what}: {m}") },
        }
    }

    fn load_buffers(&mut self, mut blob: Option<Vec<u8>>) -> Result<(), SceneError> {
        let path = self.path;
        for buffer in self.doc.buffers() {
            let index = buffer.index();
            let missing = |message: String| SceneError::MissingBuffer { path: path.to_owned(), buffer: index, message };
            let data = match buffer.source() {
                gltf::buffer::Source::Bin => blob.take().ok_or_else(|| {
                    missing("refers to the GLB BIN chunk, which is absent (or already used by another buffer)".into())
                })?,
                gltf::buffer::Source::Uri(uri) => {
                    self.read_uri(uri).map_err(|e| self.uri_error(e, uri, &format!("buffer {index}"), Some(index)))?
                }
            };
            if data.len() < buffer.length() {
                return Err(missing(format!(
                    "holds {} bytes but declares byteLength {} (truncated file?)",
                    data.len(),
                    buffer.length()
                )));
            }
            self.buffers.push(data);
        }
        Ok(())
    }

    /// Every buffer view must lie inside its buffer; after this, slicing a view is safe.
    fn check_views(&self) -> Result<(), SceneError> {
        for view in self.doc.views() {
            let len = self.buffers[view.buffer().index()].len();
            let end = view.offset().checked_add(view.length());
            if !matches!(end, Some(end) if end <= len) {
                return Err(self.too_large(format!(
                    "buffer view {} spans bytes {}..{} of buffer {}, which holds {len} bytes",
                    view.index(),
                    view.offset(),
                    view.offset() as u128 + view.length() as u128,
                    view.buffer().index()
                )));
            }
        }
        Ok(())
    }

    fn view_bytes(&self, view: &gltf::buffer::View) -> &[u8] {
        // Bounds checked in `check_views`.
        &self.buffers[view.buffer().index()][view.offset()..view.offset() + view.length()]
    }

    fn walk_nodes(&mut self) -> Result<(), SceneError> {
        let node_count = self.nodes.len();
        let root_sets: Vec<Vec<usize>> = if let Some(scene) = self.doc.default_scene() {
            vec![scene.nodes().map(|n| n.index()).collect()]
        } else if self.doc.scenes().len() > 0 {
            self.doc.scenes().map(|s| s.nodes().map(|n| n.index()).collect()).collect()
        } else {
            // No scene at all: every node that is nobody's child is a root.
            let mut is_child = vec![false; node_count];
            for n in &self.nodes {
                for c in n.children() {
                    is_child[c.index()] = true;
                }
            }
            vec![(0..node_count).filter(|&i| !is_child[i]).collect()]
        };
        // `visited[i] == s + 1`: node i was reached in scene s. One array for all scenes, so
        // that a file of millions of scenes does not allocate one per scene.
        let mut visited = vec![0u32; node_count];
        for (s, roots) in root_sets.iter().enumerate() {
            let stamp = u32::try_from(s + 1).map_err(|_| self.gltf_err("more than 2^32 scenes".into()))?;
            // A node reached twice within one scene is either a cycle or a child shared by two
            // parents; both are invalid glTF, and both could make a traversal loop forever or
            // grow exponentially, so both are refused.
            let mut stack: Vec<(usize, Mat4, usize)> = roots.iter().rev().map(|&i| (i, Mat4::IDENTITY, 0)).collect();
            while let Some((index, parent, depth)) = stack.pop() {
                if visited[index] == stamp {
                    return Err(self.gltf_err(format!(
                        "node {index} is reached twice: the node hierarchy has a cycle or a shared child (glTF requires disjoint trees)"
                    )));
                }
                visited[index] = stamp;
                if depth > MAX_NODE_DEPTH {
                    return Err(self.gltf_err(format!("node hierarchy deeper than {MAX_NODE_DEPTH} levels")));
                }
                // Every visit is work: charged before it is done.
                self.take("nodes", 1, "nodes visited")?;
                let node = self.nodes[index].clone();
                let local = Mat4::from_cols_array_2d(&node.transform().matrix());
                if !local.is_finite() {
                    return Err(SceneError::NonFinite {
                        path: self.path.to_owned(),
                        what: format!("node {index} transform"),
                    });
                }
                let world = parent * local;
                if let Some(mesh) = node.mesh() {
                    self.take("instances", 1, "mesh instances")?;
                    self.add_mesh_instance(mesh.index(), world)?;
                }
                if let Some(camera) = node.camera() {
                    // The gltf crate's `Camera::projection` unwraps the object its type names,
                    // which its validator requires only one of the two of to be there.
                    let cj = &self.doc.as_json().cameras[camera.index()];
                    let present = match cj.type_ {
                        gltf::json::validation::Checked::Valid(gltf::json::camera::Type::Perspective) => cj.perspective.is_some(),
                        gltf::json::validation::Checked::Valid(gltf::json::camera::Type::Orthographic) => cj.orthographic.is_some(),
                        gltf::json::validation::Checked::Invalid => false,
                    };
                    if !present {
                        return Err(self.gltf_err(format!("camera {}: its type's projection object is missing", camera.index())));
                    }
                    let (yfov, aspect_ratio) = match camera.projection() {
                        gltf::camera::Projection::Perspective(p) => (Some(p.yfov()), p.aspect_ratio()),
                        gltf::camera::Projection::Orthographic(_) => (None, None),
                    };
                    self.out.cameras.push(GltfCamera {
                        name: node.name().or(camera.name()).map(str::to_owned),
                        node: index,
                        world,
                        yfov,
                        aspect_ratio,
                    });
                }
                for c in node.children().collect::<Vec<_>>().into_iter().rev() {
                    stack.push((c.index(), world, depth + 1));
                }
            }
        }
        Ok(())
    }

    fn add_mesh_instance(&mut self, mesh_index: usize, world: Mat4) -> Result<(), SceneError> {
        let mesh = self.meshes[mesh_index].clone();
        let mesh_name = mesh.name().map(|n| format!(" ('{n}')")).unwrap_or_default();
        // Every primitive is looked at, skipped or not: all are charged before the loop.
        let prim_count = mesh.primitives().len();
        self.take("primitives", prim_count, &format!("mesh {mesh_index}{mesh_name}: primitives looked at"))?;
        for prim in mesh.primitives() {
            let what = format!("mesh {mesh_index}{mesh_name} primitive {}", prim.index());
            match prim.mode() {
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan => {}
                Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip => {
                    self.out.skipped_primitives += 1;
                    continue;
                }
            }
            let Some(positions) = prim.get(&gltf::Semantic::Positions) else {
                self.out.skipped_primitives += 1;
                continue;
            };
            let material_index = prim.material().index();
            let material = self.material(material_index)?;
            let base_texture = material_index
                .and_then(|i| self.doc_materials.get(i))
                .and_then(|m| m.pbr_metallic_roughness().base_color_texture());
            let transform = base_texture.as_ref().and_then(|t| t.texture_transform());
            let uv_set = base_texture
                .as_ref()
                .map(|t| transform.as_ref().and_then(|x| x.tex_coord()).unwrap_or(t.tex_coord()));
            let uv_transform = match &transform {
                Some(x) => Some(uv_transform(x.offset(), x.rotation(), x.scale()).ok_or_else(|| SceneError::NonFinite {
                    path: self.path.to_owned(),
                    what: format!("{what}: KHR_texture_transform of its material's base colour texture"),
                })?),
                None => None,
            };
            let key = (mesh_index, prim.index(), uv_set.unwrap_or(0));
            let geometry = match self.primitives.get(&key) {
                Some(g) => g.clone(),
                None => {
                    self.charge_accessors(&prim, uv_set.unwrap_or(0), &what)?;
                    let g = Rc::new(self.read_primitive(&prim, &positions, uv_set.unwrap_or(0), &what)?);
                    self.primitives.insert(key, g.clone());
                    g
                }
            };
            self.append_instance(&geometry, world, material, uv_transform, &what)?;
        }
        Ok(())
    }

    /// Charges the elements of every accessor [`Self::read_primitive`] will read, and refuses
    /// an accessor without a buffer view (zero-filled) that declares more than the budget's
    /// `zero_filled`.
    fn charge_accessors(&mut self, prim: &gltf::Primitive, uv_set: u32, what: &str) -> Result<(), SceneError> {
        let semantics = [gltf::Semantic::Positions, gltf::Semantic::Normals, gltf::Semantic::TexCoords(uv_set)];
        let accessors = semantics.iter().filter_map(|s| prim.get(s)).chain(prim.indices());
        for acc in accessors.collect::<Vec<_>>() {
            if acc.view().is_none() && acc.count() > self.budget.zero_filled {
                return Err(self.too_large(format!(
                    "{what}: accessor {} has no buffer view and declares {} elements (all zeros); at most {} are read \
                     (Budget::zero_filled; raise it through scene::file::load_scene_with_budget if the file is trusted)",
                    acc.index(),
                    acc.count(),
                    self.budget.zero_filled
                )));
            }
            self.take("accessor_elements", acc.count(), &format!("{what}: accessor {} elements", acc.index()))?;
        }
        Ok(())
    }

    fn append_instance(&mut self, g: &Primitive, world: Mat4, material: u32, uv_transform: Option<UvTransform>, what: &str) -> Result<(), SceneError> {
        if !self.budget.fits(g.positions.len(), g.triangles.len()) {
            return Err(self.too_large(format!(
                "{what}: {} vertices and {} triangles more would exceed the scene limits (at most {} vertices and {} triangles in all)",
                g.positions.len(),
                g.triangles.len(),
                super::mesh::MAX_VERTICES,
                super::mesh::MAX_TRIANGLES
            )));
        }
        self.budget.charge(g.positions.len(), g.triangles.len());
        let mut part = MeshData {
            vertices: g
                .positions
                .iter()
                .zip(&g.normals)
                .zip(&g.uvs)
                .map(|((&p, &n), &uv)| vertex(p, n, uv_transform.map_or(uv, |t| t.apply(uv))))
                .collect(),
            triangles: g.triangles.iter().map(|&v| Triangle { v, material: 0 }).collect(),
            materials: Vec::new(),
            textures: Vec::new(),
        };
        part.transform(world);
        if let Some(i) = part.first_non_finite() {
            return Err(SceneError::NonFinite {
                path: self.path.to_owned(),
                what: format!("{what}: vertex {i} after its node transform"),
            });
        }
        let v0 = self.out.mesh.vertices.len() as u32;
        self.out.mesh.vertices.append(&mut part.vertices);
        self.out.mesh.triangles.extend(part.triangles.iter().map(|t| Triangle { v: t.v.map(|i| i + v0), material }));
        Ok(())
    }

    fn read_primitive(
        &self,
        prim: &gltf::Primitive,
        positions: &gltf::Accessor,
        uv_set: u32,
        what: &str,
    ) -> Result<Primitive, SceneError> {
        let non_finite = |attr: &str, i: usize| SceneError::NonFinite {
            path: self.path.to_owned(),
            what: format!("{what} {attr} element {i}"),
        };
        let positions: Vec<Vec3> = self
            .read_floats(positions, Dimensions::Vec3, self.budget.vertices, &format!("{what} POSITION"))?
            .chunks_exact(3)
            .map(Vec3::from_slice)
            .collect();
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return Err(non_finite("POSITION", i));
        }
        let n = positions.len();
        let attribute = |semantic: gltf::Semantic,
                         dims: Dimensions,
                         name: &str|
         -> Result<Option<Vec<f32>>, SceneError> {
            let Some(acc) = prim.get(&semantic) else { return Ok(None) };
            if acc.count() != n {
                return Err(self.gltf_err(format!("{what}: {name} has {} elements but POSITION has {n}", acc.count())));
            }
            self.read_floats(&acc, dims, n, &format!("{what} {name}")).map(Some)
        };

        // Indices first: normals may have to be computed from them.
        let corner_count;
        let corners: Vec<u32> = match prim.indices() {
            Some(acc) => {
                let corners = self.read_indices(&acc, &format!("{what} indices"))?;
                if let Some(&bad) = corners.iter().find(|&&i| i as usize >= n) {
                    return Err(SceneError::InvalidIndex {
                        path: self.path.to_owned(),
                        what: format!("{what}: vertex index"),
                        index: u64::from(bad),
                        count: n as u64,
                    });
                }
                corner_count = corners.len();
                corners
            }
            None => {
                corner_count = n;
                Vec::new()
            }
        };
        // Counted from the corners before the list is built.
        let triangle_count = match prim.mode() {
            Mode::Triangles => corner_count / 3,
            _ => corner_count.saturating_sub(2),
        };
        if triangle_count > self.budget.triangles {
            return Err(self.too_large(format!(
                "{what}: {triangle_count} triangles would exceed the limit (Budget::triangles, {} left of it); \
                 raise Budget::triangles through scene::file::load_scene_with_budget if the file is trusted",
                self.budget.triangles
            )));
        }
        let corner = |i: usize| if corners.is_empty() { i as u32 } else { corners[i] };
        let triangles: Vec<[u32; 3]> = match prim.mode() {
            Mode::Triangles => {
                if corner_count % 3 != 0 {
                    return Err(self.gltf_err(format!(
                        "{what}: {corner_count} vertex indices is not a multiple of 3 for a triangle list"
                    )));
                }
                (0..corner_count / 3).map(|t| [corner(3 * t), corner(3 * t + 1), corner(3 * t + 2)]).collect()
            }
            // Every other triangle of a strip is wound the other way; swapping its first two
            // corners keeps the whole strip facing one side.
            Mode::TriangleStrip => (0..corner_count.saturating_sub(2))
                .map(|i| {
                    if i % 2 == 0 {
                        [corner(i), corner(i + 1), corner(i + 2)]
                    } else {
                        [corner(i + 1), corner(i), corner(i + 2)]
                    }
                })
                .collect(),
            Mode::TriangleFan => {
                (1..corner_count.saturating_sub(1)).map(|i| [corner(0), corner(i), corner(i + 1)]).collect()
            }
            _ => unreachable!("non-triangle modes are skipped by the caller"),
        };
        let normals = match attribute(gltf::Semantic::Normals, Dimensions::Vec3, "NORMAL")? {
            Some(flat) => {
                let mut normals: Vec<Vec3> = flat.chunks_exact(3).map(Vec3::from_slice).collect();
                if let Some(i) = normals.iter().position(|v| !v.is_finite()) {
                    return Err(non_finite("NORMAL", i));
                }
                // Zero-length normals (seen in real exports) get the computed smooth normal.
                if normals.iter().any(|v| v.length_squared() < 1e-20) {
                    let smooth = smooth_normals(&positions, &triangles);
                    for (v, s) in normals.iter_mut().zip(smooth) {
                        if v.length_squared() < 1e-20 {
                            *v = s;
                        }
                    }
                }
                normals.into_iter().map(|v| v.normalize()).collect()
            }
            None => smooth_normals(&positions, &triangles),
        };
        let uvs = match attribute(gltf::Semantic::TexCoords(uv_set), Dimensions::Vec2, &format!("TEXCOORD_{uv_set}"))? {
            Some(flat) => {
                if let Some(i) = flat.iter().position(|v| !v.is_finite()) {
                    return Err(non_finite(&format!("TEXCOORD_{uv_set}"), i / 2));
                }
                flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
            }
            None => vec![[0.0, 0.0]; n],
        };
        Ok(Primitive { positions, normals, uvs, triangles })
    }

    /// Checks an accessor's layout against its view and returns the view's bytes from the
    /// accessor's offset on, and the stride; `None` when it has no view (all zeros, sparse
    /// aside). Element i then starts at `i * stride`, and all `count` elements are in bounds.
    fn layout(&self, acc: &gltf::Accessor, what: &str) -> Result<Option<(&[u8], usize)>, SceneError> {
        let elem = acc.data_type().size() * acc.dimensions().multiplicity();
        let Some(view) = acc.view() else { return Ok(None) };
        let stride = view.stride().unwrap_or(elem);
        if stride < elem {
            return Err(self.gltf_err(format!(
                "{what}: buffer view {} has byteStride {stride}, smaller than the {elem}-byte element",
                view.index()
            )));
        }
        let bytes = self.view_bytes(&view);
        let needed = match acc.count() {
            0 => Some(acc.offset()),
            c => {
                (c - 1).checked_mul(stride).and_then(|s| s.checked_add(elem)).and_then(|s| s.checked_add(acc.offset()))
            }
        };
        if !matches!(needed, Some(needed) if needed <= bytes.len()) {
            return Err(self.too_large(format!(
                "{what}: accessor {} reads {} elements of {elem} bytes (stride {stride}) from offset {}, but buffer view {} holds only {} bytes",
                acc.index(),
                acc.count(),
                acc.offset(),
                view.index(),
                bytes.len()
            )));
        }
        Ok(Some((&bytes[acc.offset()..], stride)))
    }

    fn check_count(&self, acc: &gltf::Accessor, max: usize, what: &str) -> Result<(), SceneError> {
        if acc.count() > max {
            return Err(self.too_large(format!(
                "{what}: accessor {} has {} elements, over the {max} that the scene limits allow",
                acc.index(),
                acc.count()
            )));
        }
        Ok(())
    }

    /// Reads a float-valued accessor of the expected shape into a flat vector, normalising
    /// integer components when the accessor says so.
    fn read_floats(
        &self,
        acc: &gltf::Accessor,
        dims: Dimensions,
        max: usize,
        what: &str,
    ) -> Result<Vec<f32>, SceneError> {
        if acc.dimensions() != dims {
            return Err(self.gltf_err(format!(
                "{what}: accessor {} is {:?}, expected {dims:?}",
                acc.index(),
                acc.dimensions()
            )));
        }
        self.check_count(acc, max, what)?;
        let ty = acc.data_type();
        let k = dims.multiplicity();
        let normalized = acc.normalized();
        let decode = move |b: &[u8]| -> f32 {
            match ty {
                DataType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                DataType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
                DataType::I8 if normalized => (b[0] as i8 as f32 / 127.0).max(-1.0),
                DataType::I8 => b[0] as i8 as f32,
                DataType::U8 if normalized => b[0] as f32 / 255.0,
                DataType::U8 => b[0] as f32,
                DataType::I16 if normalized => (i16::from_le_bytes([b[0], b[1]]) as f32 / 32767.0).max(-1.0),
                DataType::I16 => i16::from_le_bytes([b[0], b[1]]) as f32,
                DataType::U16 if normalized => u16::from_le_bytes([b[0], b[1]]) as f32 / 65535.0,
                DataType::U16 => u16::from_le_bytes([b[0], b[1]]) as f32,
            }
        };
        let mut out = vec![0.0f32; acc.count() * k];
        let size = ty.size();
        if let Some((bytes, stride)) = self.layout(acc, what)? {
            for (i, chunk) in out.chunks_exact_mut(k).enumerate() {
                let e = &bytes[i * stride..];
                for (c, v) in chunk.iter_mut().enumerate() {
                    *v = decode(&e[c * size..]);
                }
            }
        }
        if let Some(sparse) = acc.sparse() {
            let (indices, values) = self.sparse_parts(acc, &sparse, size * k, what)?;
            for (j, index) in indices.into_iter().enumerate() {
                let e = &values[j * size * k..];
                for c in 0..k {
                    out[index * k + c] = decode(&e[c * size..]);
                }
            }
        }
        Ok(out)
    }

    /// Reads an index accessor (unsigned integer scalars).
    fn read_indices(&self, acc: &gltf::Accessor, what: &str) -> Result<Vec<u32>, SceneError> {
        if acc.dimensions() != Dimensions::Scalar {
            return Err(self.gltf_err(format!(
                "{what}: accessor {} is {:?}, expected Scalar",
                acc.index(),
                acc.dimensions()
            )));
        }
        // A strip or fan can have at most triangles + 2 corners; a list 3 per triangle.
        self.check_count(acc, self.budget.triangles.saturating_mul(3), what)?;
        let ty = acc.data_type();
        let decode = move |b: &[u8]| -> u32 {
            match ty {
                DataType::U8 => u32::from(b[0]),
                DataType::U16 => u32::from(u16::from_le_bytes([b[0], b[1]])),
                _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            }
        };
        if !matches!(ty, DataType::U8 | DataType::U16 | DataType::U32) {
            return Err(self.gltf_err(format!(
                "{what}: accessor {} has component type {ty:?}; indices must be unsigned integers",
                acc.index()
            )));
        }
        let mut out = vec![0u32; acc.count()];
        if let Some((bytes, stride)) = self.layout(acc, what)? {
            for (i, v) in out.iter_mut().enumerate() {
                *v = decode(&bytes[i * stride..]);
            }
        }
        if let Some(sparse) = acc.sparse() {
            let (indices, values) = self.sparse_parts(acc, &sparse, ty.size(), what)?;
            for (j, index) in indices.into_iter().enumerate() {
                out[index] = decode(&values[j * ty.size()..]);
            }
        }
        Ok(out)
    }

    /// Validates a sparse accessor's index and value arrays; returns the (checked) element
    /// indices and the tightly packed value bytes.
    fn sparse_parts(
        &self,
        acc: &gltf::Accessor,
        sparse: &gltf::accessor::sparse::Sparse,
        elem: usize,
        what: &str,
    ) -> Result<(Vec<usize>, &[u8]), SceneError> {
        let count = sparse.count();
        if count > acc.count() {
            return Err(self.gltf_err(format!(
                "{what}: sparse accessor {} substitutes {count} elements of {}",
                acc.index(),
                acc.count()
            )));
        }
        let slice = |view: gltf::buffer::View, offset: usize, len: usize, part: &str| -> Result<&[u8], SceneError> {
            let bytes = self.view_bytes(&view);
            match offset.checked_add(len) {
                Some(end) if end <= bytes.len() => Ok(&bytes[offset..end]),
                _ => Err(self.too_large(format!(
                    "{what}: sparse {part} of accessor {} need {len} bytes from offset {offset} of buffer view {}, which holds {}",
                    acc.index(),
                    view.index(),
                    bytes.len()
                ))),
            }
        };
        let idx = sparse.indices();
        let isize_ = idx.index_type().size();
        let index_bytes = slice(idx.view(), idx.offset(), count * isize_, "indices")?;
        let values = sparse.values();
        let value_bytes = slice(values.view(), values.offset(), count * elem, "values")?;
        let mut indices = Vec::with_capacity(count);
        for b in index_bytes.chunks_exact(isize_) {
            let i = match isize_ {
                1 => u32::from(b[0]),
                2 => u32::from(u16::from_le_bytes([b[0], b[1]])),
                _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            } as usize;
            if i >= acc.count() {
                return Err(SceneError::InvalidIndex {
                    path: self.path.to_owned(),
                    what: format!("{what}: sparse accessor {} element index", acc.index()),
                    index: i as u64,
                    count: acc.count() as u64,
                });
            }
            indices.push(i);
        }
        Ok((indices, value_bytes))
    }

    /// The output index of a glTF material (converted on first use).
    fn material(&mut self, index: Option<usize>) -> Result<u32, SceneError> {
        if let Some(&i) = self.materials.get(&index) {
            return Ok(i);
        }
        let material = match index {
            // glTF's default material: white, metallic 1 and roughness 1 -- a rough surface,
            // hence diffuse.
            None => Material::diffuse(Vec3::ONE),
            Some(i) => {
                let m = self.doc_materials[i].clone();
                self.convert_material(&m)?
            }
        };
        let out = self.out.mesh.materials.len() as u32;
        self.out.mesh.materials.push(material);
        self.materials.insert(index, out);
        Ok(out)
    }

    fn convert_material(&mut self, m: &gltf::Material) -> Result<Material, SceneError> {
        let index = m.index().unwrap_or(0);
        let what = match m.name() {
            Some(n) => format!("material {index} ('{n}')"),
            None => format!("material {index}"),
        };
        let pbr = m.pbr_metallic_roughness();
        let transmission = m.transmission().map_or(0.0, |t| t.transmission_factor());
        let kind = if m.unlit() {
            MaterialKind::Unlit
        } else if pbr.metallic_factor() >= 0.9 && pbr.roughness_factor() <= 0.1 {
            MaterialKind::Mirror
        } else if transmission > 0.0 {
            MaterialKind::Refractor
        } else {
            MaterialKind::Diffuse
        };
        let base_color = pbr.base_color_factor();
        let e = m.emissive_factor();
        let strength = m.emissive_strength().unwrap_or(1.0);
        let emission = [e[0] * strength, e[1] * strength, e[2] * strength, 0.0];
        let ior = m.ior().unwrap_or(1.5);
        let finite = base_color.iter().chain(&emission).chain([&ior, &transmission]).all(|v| v.is_finite());
        if !finite {
            return Err(SceneError::NonFinite { path: self.path.to_owned(), what: format!("{what} factors") });
        }
        if kind == MaterialKind::Refractor && ior < 1.0 {
            return Err(self.gltf_err(format!("{what}: KHR_materials_ior ior {ior} is below 1")));
        }
        // KHR_materials_volume: a volume of positive thickness, or thin-walled.
        let mut flags = 0;
        let mut absorption = [0.0, 0.0, 0.0, Material::DEFAULT_ALPHA_CUTOFF];
        if kind == MaterialKind::Refractor {
            match m.volume() {
                Some(v) if v.thickness_factor() != 0.0 => {
                    let (t, d, c) = (v.thickness_factor(), v.attenuation_distance(), v.attenuation_color());
                    if !(t.is_finite() && t > 0.0) {
                        return Err(self.gltf_err(format!("{what}: KHR_materials_volume thicknessFactor {t} must be a non-negative number")));
                    }
                    if d.is_nan() || d <= 0.0 {
                        return Err(self.gltf_err(format!("{what}: KHR_materials_volume attenuationDistance {d} must be positive")));
                    }
                    if !c.iter().all(|c| c.is_finite() && (0.0..=1.0).contains(c)) {
                        return Err(self.gltf_err(format!("{what}: KHR_materials_volume attenuationColor {c:?} must lie in [0, 1]")));
                    }
                    let sigma = Material::absorption_from_attenuation(Vec3::from(c), d);
                    absorption = [sigma.x, sigma.y, sigma.z, Material::DEFAULT_ALPHA_CUTOFF];
                }
                _ => flags |= Material::FLAG_THIN,
            }
        }
        match m.alpha_mode() {
            gltf::material::AlphaMode::Opaque => {}
            gltf::material::AlphaMode::Mask => {
                let cutoff = m.alpha_cutoff().unwrap_or(Material::DEFAULT_ALPHA_CUTOFF);
                if !(cutoff.is_finite() && cutoff >= 0.0) {
                    return Err(self.gltf_err(format!("{what}: alphaCutoff {cutoff} must be a non-negative number")));
                }
                flags |= Material::FLAG_ALPHA_MASK;
                absorption[3] = cutoff;
            }
            gltf::material::AlphaMode::Blend => flags |= Material::FLAG_ALPHA_BLEND,
        }
        let base_color_texture = match pbr.base_color_texture() {
            Some(info) => self.texture(info.texture().source().index(), &what)?,
            None => Material::NO_TEXTURE,
        };
        Ok(Material {
            base_color: base_color.map(|c| c.max(0.0)),
            emission: emission.map(|c| c.max(0.0)),
            kind: kind as u32,
            base_color_texture,
            ior,
            flags,
            absorption,
        })
    }

    /// The output index of a glTF image as a base colour (sRGB) texture.
    fn texture(&mut self, image_index: usize, material: &str) -> Result<u32, SceneError> {
        if let Some(&t) = self.textures.get(&image_index) {
            return Ok(t);
        }
        let what = format!("image {image_index} (base colour of {material})");
        let image = self.images[image_index].clone();
        // The gltf crate's `Image::source` unwraps what its validator does not require: an
        // image with neither `uri` nor `bufferView`, or a `bufferView` without `mimeType`
        // (found by fuzzing, tests/fuzz_regressions/gltf_import/).
        let json = &self.doc.as_json().images[image_index];
        match (&json.uri, &json.buffer_view, &json.mime_type) {
            (None, None, _) => return Err(self.gltf_err(format!("{what}: has neither a uri nor a bufferView"))),
            (_, Some(_), None) => return Err(self.gltf_err(format!("{what}: a bufferView image needs a mimeType"))),
            _ => {}
        }
        let (bytes, file): (Vec<u8>, PathBuf) = match image.source() {
            gltf::image::Source::View { view, .. } => (self.view_bytes(&view).to_vec(), self.path.to_owned()),
            gltf::image::Source::Uri { uri, .. } => {
                let bytes = self.read_uri(uri).map_err(|e| self.uri_error(e, uri, &what, None))?;
                let file = match (uri.starts_with("data:"), self.base_dir) {
                    (false, Some(b)) => b.join(percent_decode(uri).unwrap_or_default()),
                    _ => self.path.to_owned(),
                };
                (bytes, file)
            }
        };
        // The texel budget is charged from the header's size, before anything is decoded.
        let texture = decode_base_color(&bytes, &file, &what, &mut self.budget)?;
        let out = self.out.mesh.textures.len() as u32;
        self.out.mesh.textures.push(texture);
        self.textures.insert(image_index, out);
        Ok(out)
    }
}

/// The gltf crate's validation, preceded by the one check it relies on without making: its
/// POSITION hook indexes the accessor array directly, so an out-of-range POSITION accessor
/// would panic inside the validator.
fn validate(doc: &gltf::Document, path: &Path) -> Result<(), SceneError> {
    use gltf::json::validation::Validate;
    let root = doc.as_json();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            for accessor in prim.attributes.values() {
                if accessor.value() >= root.accessors.len() {
                    return Err(SceneError::InvalidIndex {
                        path: path.to_owned(),
                        what: format!("mesh {m} primitive {p}: attribute accessor"),
                        index: accessor.value() as u64,
                        count: root.accessors.len() as u64,
                    });
                }
            }
        }
    }
    let mut errors = Vec::new();
    root.validate(root, gltf::json::Path::new, &mut |p: &dyn Fn() -> gltf::json::Path, e| errors.push((p(), e)));
    if errors.is_empty() {
        Ok(())
    } else {
        Err(map_gltf_error(gltf::Error::Validation(errors), path))
    }
}

/// The GLB header must describe a file that is really there: the gltf crate trusts the length
/// field (and in its reader path allocates it).
fn check_glb_header(bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < 20 {
        return Err(format!("GLB file of {} bytes is too short for its headers (truncated?)", bytes.len()));
    }
    let word = |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    let (version, length) = (word(4), word(8) as usize);
    if version != 2 {
        return Err(format!("GLB version {version}; only glTF 2.0 is supported"));
    }
    if length < 20 || length > bytes.len() {
        return Err(format!("GLB header says {length} bytes but the file has {} (truncated?)", bytes.len()));
    }
    Ok(())
}

fn map_gltf_error(e: gltf::Error, path: &Path) -> SceneError {
    let path = path.to_owned();
    match e {
        gltf::Error::Validation(errors) => {
            if errors.iter().all(|(_, e)| matches!(e, gltf::json::validation::Error::Unsupported)) {
                let list: Vec<String> = errors.iter().map(|(p, _)| p.to_string()).collect();
                return SceneError::Unsupported {
                    path,
                    message: format!("required extension(s) not supported: {}", list.join(", ")),
                };
            }
            let shown: Vec<String> = errors.iter().take(5).map(|(p, e)| format!("{p}: {e}")).collect();
            let more = if errors.len() > 5 { format!(" (and {} more)", errors.len() - 5) } else { String::new() };
            SceneError::Gltf { path, message: format!("validation failed: {}{more}", shown.join("; ")) }
        }
        gltf::Error::Deserialize(e) => SceneError::Gltf { path, message: format!("JSON: {e}") },
        gltf::Error::Binary(e) => SceneError::Gltf { path, message: format!("GLB container: {e}") },
        gltf::Error::Io(source) => SceneError::Io { path, source },
        other => SceneError::Gltf { path, message: other.to_string() },
    }
}

enum UriError {
    /// Missing or unreadable (a file inside the directory).
    Io(PathBuf, std::io::Error),
    /// Outside the directory, or not a regular file.
    Forbidden(String),
    /// Over the byte budget (the message names it).
    TooLarge(String),
    Unsupported(String),
    Invalid(String),
}

/// Percent-decoding of a relative URI; `None` for a bad escape or a result that is not UTF-8.
fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// Standard or URL-safe base64, padding optional; `None` on any other character.
pub(crate) fn base64_decode(s: &str) -> Option<Vec<u8>> {
    let s = s.trim_end_matches('=');
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0u32);
    for c in s.bytes() {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            _ => return None,
        };
        acc = (acc << 6) | u32::from(v);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    // A single leftover sextet cannot encode a byte.
    (bits < 6).then_some(out)
}

/// KHR_texture_transform as an affine map of texture coordinates: uv' = T R S uv (glTF's
/// order), R turning the UVs counter-clockwise in texture space, whose v points down:
/// u' = cos r u + sin r v, v' = -sin r u + cos r v.
#[derive(Clone, Copy, Debug, PartialEq)]
struct UvTransform {
    /// Rows of the 2x3 matrix: u' = m[0] . (u, v, 1), v' = m[1] . (u, v, 1).
    m: [[f32; 3]; 2],
}

impl UvTransform {
    fn apply(&self, uv: [f32; 2]) -> [f32; 2] {
        let [a, b] = self.m;
        [a[0] * uv[0] + a[1] * uv[1] + a[2], b[0] * uv[0] + b[1] * uv[1] + b[2]]
    }
}

/// The transform of `offset`, `rotation` (radians) and `scale`; `None` when a value is not finite.
fn uv_transform(offset: [f32; 2], rotation: f32, scale: [f32; 2]) -> Option<UvTransform> {
    if !offset.iter().chain(&scale).chain([&rotation]).all(|v| v.is_finite()) {
        return None;
    }
    let (s, c) = rotation.sin_cos();
    // T R S: the columns of R S are (c sx, -s sx) and (s sy, c sy).
    Some(UvTransform { m: [[c * scale[0], s * scale[1], offset[0]], [-s * scale[0], c * scale[1], offset[1]]] })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::test_util::{base64, temp_dir, Doc};
    use glam::Vec4;
    use serde_json::json;

    fn import_text(text: &str) -> Result<ImportedGltf, SceneError> {
        import_gltf_bytes(text.as_bytes(), None, Path::new("test.gltf"), &Budget::default())
    }

    fn import(doc: &Doc) -> Result<ImportedGltf, SceneError> {
        import_text(&doc.gltf_text())
    }

    fn pos(m: &MeshData, i: usize) -> Vec3 {
        Vec4::from(m.vertices[i].pos_u).truncate()
    }

    fn nrm(m: &MeshData, i: usize) -> Vec3 {
        Vec4::from(m.vertices[i].normal_v).truncate()
    }

    fn asset(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/assets").join(name)
    }

    /// No test may get its error from the `catch_unwind` backstop: that would mean a check is
    /// missing.
    fn assert_clean_error(e: &SceneError) {
        assert!(!e.to_string().contains("panicked"), "error came from a panic: {e}");
    }

    #[test]
    fn imports_a_minimal_gltf_with_computed_normals() {
        let out = import(&Doc::quad()).unwrap();
        assert_eq!(out.mesh.vertices.len(), 4);
        assert_eq!(out.mesh.triangles.len(), 2);
        assert_eq!(out.mesh.materials.len(), 1);
        assert_eq!(out.mesh.materials[0].kind(), MaterialKind::Diffuse);
        for i in 0..4 {
            assert!((nrm(&out.mesh, i) - Vec3::Y).length() < 1e-6);
        }
        // The same as GLB.
        let glb = Doc::quad().glb();
        let out = import_gltf_bytes(&glb, None, Path::new("q.glb"), &Budget::default()).unwrap();
        assert_eq!(out.mesh.triangles.len(), 2);
    }

    #[test]
    fn imports_the_bundled_assets() {
        for (name, tris) in
            [("teapot_classic_obj.glb", 6320), ("stanford_bunny.glb", 69451), ("stanford_dragon_93k.glb", 93600)]
        {
            let out = import_gltf(&asset(name), &Budget::default()).unwrap();
            assert_eq!(out.mesh.triangles.len(), tris, "{name}");
            assert!(out.mesh.first_non_finite().is_none());
            let n = out.mesh.vertices.len() as u32;
            assert!(out.mesh.triangles.iter().all(|t| t.v.iter().all(|&i| i < n)));
        }
    }

    #[test]
    fn node_transforms_compose_down_the_hierarchy() {
        let mut doc = Doc::quad();
        // Parent: translate (10, 0, 0); child: rotate 90 degrees about X (quaternion), scale 2,
        // holding the mesh. +Y normals turn into +Z.
        let s = std::f32::consts::FRAC_1_SQRT_2;
        doc.json["nodes"] = json!([
            { "translation": [10.0, 0.0, 0.0], "children": [1] },
            { "mesh": 0, "rotation": [s, 0.0, 0.0, s], "scale": [2.0, 2.0, 2.0] }
        ]);
        let out = import(&doc).unwrap();
        // Vertex 2 = (1, 0, 1): scaled (2, 0, 2), rotated about X by 90: (2, -2, 0), moved: (12, -2, 0).
        assert!((pos(&out.mesh, 2) - Vec3::new(12.0, -2.0, 0.0)).length() < 1e-5, "{}", pos(&out.mesh, 2));
        assert!((nrm(&out.mesh, 2) - Vec3::Z).length() < 1e-5, "{}", nrm(&out.mesh, 2));
        // A mesh used by two nodes is instanced twice.
        doc.json["nodes"] = json!([{ "mesh": 0 }, { "mesh": 0, "translation": [0.0, 5.0, 0.0] }]);
        doc.json["scenes"] = json!([{ "nodes": [0, 1] }]);
        let out = import(&doc).unwrap();
        assert_eq!(out.mesh.triangles.len(), 4);
        assert_eq!(out.mesh.triangles[2].v, [4, 5, 6]);
        assert_eq!(pos(&out.mesh, 5).y, 5.0);
    }

    #[test]
    fn camera_nodes_are_listed_with_their_frame() {
        let mut doc = Doc::quad();
        doc.json["cameras"] = json!([{ "type": "perspective", "perspective": { "yfov": 0.8, "znear": 0.1 } }]);
        // Camera at (0, 1, 5) turned 90 degrees about Y: it looks down world -X.
        let s = std::f32::consts::FRAC_1_SQRT_2;
        doc.json["nodes"] = json!([
            { "mesh": 0 },
            { "camera": 0, "name": "cam", "translation": [0.0, 1.0, 5.0], "rotation": [0.0, s, 0.0, s] }
        ]);
        doc.json["scenes"] = json!([{ "nodes": [0, 1] }]);
        let out = import(&doc).unwrap();
        assert_eq!(out.cameras.len(), 1);
        let c = &out.cameras[0];
        assert_eq!(c.name.as_deref(), Some("cam"));
        assert_eq!(c.yfov, Some(0.8));
        let (p, f, u) = c.frame();
        assert!((p - Vec3::new(0.0, 1.0, 5.0)).length() < 1e-6);
        assert!((f - Vec3::NEG_X).length() < 1e-6, "{f}");
        assert!((u - Vec3::Y).length() < 1e-6);
    }

    #[test]
    fn materials_follow_the_shading_model() {
        let mut doc = Doc::quad();
        doc.json["extensionsUsed"] = json!([
            "KHR_materials_transmission",
            "KHR_materials_ior",
            "KHR_materials_unlit",
            "KHR_materials_emissive_strength"
        ]);
        doc.json["materials"] = json!([
            { "pbrMetallicRoughness": { "baseColorFactor": [0.9, 0.8, 0.7, 1.0], "metallicFactor": 1.0, "roughnessFactor": 0.05 } },
            { "pbrMetallicRoughness": { "metallicFactor": 0.0, "roughnessFactor": 0.0 },
              "extensions": { "KHR_materials_transmission": { "transmissionFactor": 1.0 }, "KHR_materials_ior": { "ior": 1.33 } } },
            { "pbrMetallicRoughness": { "metallicFactor": 1.0, "roughnessFactor": 0.0 }, "extensions": { "KHR_materials_unlit": {} } },
            { "pbrMetallicRoughness": { "baseColorFactor": [0.2, 0.3, 0.4, 1.0], "metallicFactor": 0.5, "roughnessFactor": 0.5 },
              "emissiveFactor": [1.0, 0.5, 0.0], "extensions": { "KHR_materials_emissive_strength": { "emissiveStrength": 4.0 } } },
            { "pbrMetallicRoughness": { "metallicFactor": 0.0, "roughnessFactor": 0.0 },
              "extensions": { "KHR_materials_transmission": { "transmissionFactor": 0.5 } } }
        ]);
        let prim = doc.json["meshes"][0]["primitives"][0].clone();
        let prims: Vec<_> = (0..5)
            .map(|m| {
                let mut p = prim.clone();
                p["material"] = json!(m);
                p
            })
            .collect();
        doc.json["meshes"][0]["primitives"] = json!(prims);
        let out = import(&doc).unwrap();
        let m = &out.mesh.materials;
        assert_eq!(m.len(), 5);
        assert_eq!(m[0].kind(), MaterialKind::Mirror);
        assert_eq!(m[0].base_color, [0.9, 0.8, 0.7, 1.0]);
        assert_eq!(m[1].kind(), MaterialKind::Refractor);
        assert_eq!(m[1].ior, 1.33);
        assert_eq!(m[2].kind(), MaterialKind::Unlit);
        assert_eq!(m[3].kind(), MaterialKind::Diffuse);
        assert_eq!(m[3].emission, [4.0, 2.0, 0.0, 0.0]);
        assert_eq!(m[4].kind(), MaterialKind::Refractor);
        assert_eq!(m[4].ior, 1.5);
        // Each primitive's triangles carry their own material.
        let per_tri: Vec<u32> = out.mesh.triangles.iter().map(|t| t.material).collect();
        assert_eq!(per_tri, vec![0, 0, 1, 1, 2, 2, 3, 3, 4, 4]);
    }

    #[test]
    fn base_color_texture_is_decoded_to_linear() {
        let mut png_bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut png_bytes, 2, 2);
            enc.set_color(png::ColorType::Rgb);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[255, 0, 0, 0, 255, 0, 0, 0, 255, 188, 188, 188]).unwrap();
        }
        let mut doc = Doc::quad();
        // The image once as a data URI, once from a buffer view: both decode.
        let view = doc.add_view(&png_bytes);
        doc.json["images"] = json!([
            { "uri": format!("data:image/png;base64,{}", base64(&png_bytes)) },
            { "bufferView": view, "mimeType": "image/png" }
        ]);
        doc.json["textures"] = json!([{ "source": 0 }, { "source": 1 }]);
        doc.json["materials"] = json!([
            { "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 }, "baseColorFactor": [1.0, 1.0, 1.0, 1.0] } },
            { "pbrMetallicRoughness": { "baseColorTexture": { "index": 1 } } }
        ]);
        // Two nodes, one per material, through a second mesh.
        let mut mesh1 = doc.json["meshes"][0].clone();
        doc.json["meshes"][0]["primitives"][0]["material"] = json!(0);
        mesh1["primitives"][0]["material"] = json!(1);
        doc.json["meshes"] = json!([doc.json["meshes"][0].clone(), mesh1]);
        doc.json["nodes"] = json!([{ "mesh": 0 }, { "mesh": 1 }]);
        doc.json["scenes"] = json!([{ "nodes": [0, 1] }]);
        let out = import(&doc).unwrap();
        assert_eq!(out.mesh.textures.len(), 2);
        for t in &out.mesh.textures {
            assert_eq!((t.width, t.height), (2, 2));
            assert_eq!(t.texels[0], [1.0, 0.0, 0.0, 1.0]);
            let grey = crate::scene::textures::srgb_to_linear(188.0 / 255.0);
            assert!((t.texels[3][0] - grey).abs() < 1e-6 && grey < 0.51 && grey > 0.49);
        }
        assert_eq!(out.mesh.materials[0].base_color_texture, 0);
        assert_eq!(out.mesh.materials[1].base_color_texture, 1);
    }

    /// A quad with TEXCOORD_0 (and TEXCOORD_1 = 2 x TEXCOORD_0) and a 2x2 RGBA texture: red,
    /// green / blue, grey; the material's base colour textureInfo is `info`.
    fn textured_quad(info: serde_json::Value) -> Doc {
        let mut png_bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut png_bytes, 2, 2);
            enc.set_color(png::ColorType::Rgb);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[255, 0, 0, 0, 255, 0, 0, 0, 255, 128, 128, 128]).unwrap();
        }
        let mut doc = Doc::quad();
        let uv0: [[f32; 2]; 4] = [[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]];
        for (set, k) in [(0, 1.0f32), (1, 2.0)] {
            let bytes: Vec<u8> = uv0.iter().flatten().flat_map(|c| (c * k).to_le_bytes()).collect();
            let view = doc.add_view(&bytes);
            let acc = doc.add_accessor(json!({ "bufferView": view, "componentType": 5126, "count": 4, "type": "VEC2" }));
            doc.json["meshes"][0]["primitives"][0]["attributes"][format!("TEXCOORD_{set}")] = json!(acc);
        }
        doc.json["images"] = json!([{ "uri": format!("data:image/png;base64,{}", base64(&png_bytes)) }]);
        doc.json["textures"] = json!([{ "source": 0 }]);
        doc.json["materials"] = json!([{ "pbrMetallicRoughness": { "baseColorTexture": info } }]);
        doc.json["meshes"][0]["primitives"][0]["material"] = json!(0);
        doc
    }

    fn uv(m: &MeshData, i: usize) -> [f32; 2] {
        [m.vertices[i].pos_u[3], m.vertices[i].normal_v[3]]
    }

    #[test]
    fn texture_transform_is_baked_into_the_texture_coordinates() {
        // Without the extension, uv as stored.
        let out = import(&textured_quad(json!({ "index": 0 }))).unwrap();
        assert_eq!(uv(&out.mesh, 2), [1.0, 1.0]);
        // offset (0.25, 0), rotation 90 degrees, scale (0.125, 0.125), texCoord 1 (uv = 2 x set
        // 0): vertex 3 has set-1 uv (2, 0). By hand: S -> (0.25, 0); R (c = 0, s = 1):
        // (c u + s v, -s u + c v) = (0, -0.25); T -> (0.25, -0.25).
        let t = json!({ "index": 0, "texCoord": 0, "extensions": { "KHR_texture_transform": {
            "offset": [0.25, 0.0], "rotation": std::f32::consts::FRAC_PI_2, "scale": [0.125, 0.125], "texCoord": 1 } } });
        let mut doc = textured_quad(t);
        doc.json["extensionsUsed"] = json!(["KHR_texture_transform"]);
        let out = import(&doc).unwrap();
        let [u3, v3] = uv(&out.mesh, 3);
        assert!((u3 - 0.25).abs() < 1e-6 && (v3 + 0.25).abs() < 1e-6, "{u3} {v3}");
        // Vertex 1, set-1 uv (0, 2): S -> (0, 0.25); R -> (0.25, 0); T -> (0.5, 0).
        let [u1, v1] = uv(&out.mesh, 1);
        assert!((u1 - 0.5).abs() < 1e-6 && v1.abs() < 1e-6, "{u1} {v1}");
        // The texel at vertex 3 (texel centres at (i + 0.5) / 2): (0.25, -0.25) wraps to the
        // centre of texel (0, 1), blue. A rotation the other way would have given (0.25, 0.25),
        // texel (0, 0), red.
        let tex = &out.mesh.textures[0];
        let texel = |u: f32, v: f32| tex.texels[(v.rem_euclid(1.0) * 2.0) as usize * 2 + (u.rem_euclid(1.0) * 2.0) as usize];
        assert_eq!(texel(u3, v3), [0.0, 0.0, 1.0, 1.0]);
        assert_eq!(texel(0.25, 0.25), [1.0, 0.0, 0.0, 1.0]);
        // A non-finite transform is refused.
        let t = json!({ "index": 0, "extensions": { "KHR_texture_transform": { "scale": [1e39, 1.0] } } });
        assert!(matches!(import(&textured_quad(t)), Err(SceneError::NonFinite { .. }) | Err(SceneError::Gltf { .. })));
    }

    #[test]
    fn volumes_thin_walls_and_alpha_modes() {
        let mut doc = Doc::quad();
        doc.json["extensionsUsed"] = json!(["KHR_materials_transmission", "KHR_materials_volume"]);
        let tr = json!({ "transmissionFactor": 1.0 });
        doc.json["materials"] = json!([
            { "extensions": { "KHR_materials_transmission": tr, "KHR_materials_volume": {
                "thicknessFactor": 0.2, "attenuationDistance": 0.5, "attenuationColor": [1.0, 0.5, 0.25] } } },
            { "extensions": { "KHR_materials_transmission": tr } },
            { "extensions": { "KHR_materials_transmission": tr, "KHR_materials_volume": { "thicknessFactor": 0.0 } } },
            { "alphaMode": "MASK", "alphaCutoff": 0.3 },
            { "alphaMode": "MASK" },
            { "alphaMode": "BLEND", "pbrMetallicRoughness": { "baseColorFactor": [1.0, 1.0, 1.0, 0.25] } }
        ]);
        let prim = doc.json["meshes"][0]["primitives"][0].clone();
        let prims: Vec<_> = (0..6)
            .map(|m| {
                let mut p = prim.clone();
                p["material"] = json!(m);
                p
            })
            .collect();
        doc.json["meshes"][0]["primitives"] = json!(prims);
        let out = import(&doc).unwrap();
        let m = &out.mesh.materials;
        // Volume: sigma = -ln(colour) / distance.
        assert_eq!((m[0].kind(), m[0].is_thin()), (MaterialKind::Refractor, false));
        let want = [0.0, 2.0 * 2f32.ln(), 2.0 * 4f32.ln()];
        for k in 0..3 {
            assert!((m[0].absorption[k] - want[k]).abs() < 1e-5, "{:?}", m[0].absorption);
        }
        // No volume, or zero thickness: thin-walled, clear.
        assert!(m[1].is_thin() && m[2].is_thin());
        assert_eq!(m[1].absorption[..3], [0.0; 3]);
        // MASK with its cutoff or glTF's default; BLEND.
        assert_eq!((m[3].flags, m[3].absorption[3]), (Material::FLAG_ALPHA_MASK, 0.3));
        assert_eq!((m[4].flags, m[4].absorption[3]), (Material::FLAG_ALPHA_MASK, 0.5));
        assert_eq!(m[5].flags, Material::FLAG_ALPHA_BLEND);
        assert_eq!(m[5].base_color[3], 0.25);
        // Bad values are errors, never panics.
        for (volume, what) in [
            (json!({ "thicknessFactor": 1.0, "attenuationDistance": 0.0 }), "attenuationDistance"),
            (json!({ "thicknessFactor": 1.0, "attenuationDistance": -1.0 }), "attenuationDistance"),
            (json!({ "thicknessFactor": 1.0, "attenuationColor": [1.5, 0.0, 0.0] }), "attenuationColor"),
            (json!({ "thicknessFactor": -1.0 }), "thicknessFactor"),
        ] {
            let mut d = Doc::quad();
            d.json["materials"] = json!([{ "extensions": { "KHR_materials_transmission": tr, "KHR_materials_volume": volume } }]);
            d.json["meshes"][0]["primitives"][0]["material"] = json!(0);
            match import(&d) {
                Err(e @ SceneError::Gltf { .. }) => assert!(e.to_string().contains(what), "{e}"),
                other => panic!("{what}: {:?}", other.map(|o| o.mesh.materials)),
            }
        }
        let mut d = Doc::quad();
        d.json["materials"] = json!([{ "alphaMode": "MASK", "alphaCutoff": -0.5 }]);
        d.json["meshes"][0]["primitives"][0]["material"] = json!(0);
        assert!(import(&d).is_err());
    }

    #[test]
    fn strips_and_fans_become_lists_and_points_are_skipped() {
        let mut doc =
            Doc::triangles(&[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0]], &[0, 1, 2, 3]);
        doc.json["meshes"][0]["primitives"][0]["mode"] = json!(5); // TRIANGLE_STRIP
        let out = import(&doc).unwrap();
        assert_eq!(out.mesh.triangles.iter().map(|t| t.v).collect::<Vec<_>>(), vec![[0, 1, 2], [2, 1, 3]]);
        // Both strip triangles face +Y.
        for t in &out.mesh.triangles {
            let [a, b, c] = t.v.map(|i| pos(&out.mesh, i as usize));
            assert!((b - a).cross(c - a).y > 0.0);
        }
        doc.json["meshes"][0]["primitives"][0]["mode"] = json!(6); // TRIANGLE_FAN
        let out = import(&doc).unwrap();
        assert_eq!(out.mesh.triangles.iter().map(|t| t.v).collect::<Vec<_>>(), vec![[0, 1, 2], [0, 2, 3]]);
        for mode in [0, 1, 2, 3] {
            doc.json["meshes"][0]["primitives"][0]["mode"] = json!(mode);
            let out = import(&doc).unwrap();
            assert_eq!(out.mesh.triangles.len(), 0);
            assert_eq!(out.skipped_primitives, 1);
        }
    }

    #[test]
    fn interleaved_normalized_and_sparse_accessors_read() {
        let mut doc = Doc::quad();
        // Normals as normalised i8 VEC3 with stride 4 (interleaved padding), all +Y.
        let normals: Vec<u8> = (0..4).flat_map(|_| [0u8, 127, 0, 0]).collect();
        let view = doc.add_view(&normals);
        doc.json["bufferViews"][view]["byteStride"] = json!(4);
        let acc = doc.add_accessor(
            json!({ "bufferView": view, "componentType": 5120, "normalized": true, "count": 4, "type": "VEC3" }),
        );
        doc.json["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = json!(acc);
        // Sparse: vertex 3 of POSITION moved to (1, 2, 0).
        let idx = doc.add_view(&3u16.to_le_bytes());
        let val: Vec<u8> = [1.0f32, 2.0, 0.0].iter().flat_map(|f| f.to_le_bytes()).collect();
        let vals = doc.add_view(&val);
        doc.json["accessors"][0]["sparse"] = json!({
            "count": 1,
            "indices": { "bufferView": idx, "componentType": 5123 },
            "values": { "bufferView": vals }
        });
        doc.json["accessors"][0]["max"] = json!([1.0, 2.0, 1.0]);
        let out = import(&doc).unwrap();
        assert_eq!(pos(&out.mesh, 3), Vec3::new(1.0, 2.0, 0.0));
        assert_eq!(pos(&out.mesh, 2), Vec3::new(1.0, 0.0, 1.0));
        assert_eq!(nrm(&out.mesh, 1), Vec3::Y);
        // A sparse index past the end.
        let bad = doc.add_view(&9u16.to_le_bytes());
        doc.json["accessors"][0]["sparse"]["indices"]["bufferView"] = json!(bad);
        let e = import(&doc).unwrap_err();
        assert!(matches!(e, SceneError::InvalidIndex { index: 9, count: 4, .. }), "{e}");
    }

    // --- Hostile input ---------------------------------------------------------------------

    #[test]
    fn truncated_glb_is_an_error_at_every_length() {
        let bytes = std::fs::read(asset("teapot_classic_obj.glb")).unwrap();
        let mut cuts: Vec<usize> = vec![0, 1, 4, 11, 12, 16, 19, 20, 21, 100, 1000, 1100, 1200];
        cuts.extend((1..40).map(|k| bytes.len() * k / 40));
        cuts.push(bytes.len() - 1);
        for cut in cuts {
            let e = import_gltf_bytes(&bytes[..cut], None, Path::new("cut.glb"), &Budget::default())
                .expect_err(&format!("cut at {cut}"));
            assert_clean_error(&e);
            assert!(
                matches!(e, SceneError::Gltf { .. } | SceneError::MissingBuffer { .. } | SceneError::TooLarge { .. }),
                "cut at {cut}: {e}"
            );
            // The same cut with the header's length patched to match, so that the truncation
            // is met inside the chunks (JSON cut short, BIN chunk or buffer too short).
            if cut >= 12 {
                let mut patched = bytes[..cut].to_vec();
                patched[8..12].copy_from_slice(&(cut as u32).to_le_bytes());
                let e = import_gltf_bytes(&patched, None, Path::new("cut.glb"), &Budget::default())
                    .expect_err(&format!("patched cut at {cut}"));
                assert_clean_error(&e);
                assert!(
                    matches!(
                        e,
                        SceneError::Gltf { .. } | SceneError::MissingBuffer { .. } | SceneError::TooLarge { .. }
                    ),
                    "patched cut at {cut}: {e}"
                );
                if cut > 2000 {
                    assert!(
                        matches!(e, SceneError::MissingBuffer { .. } | SceneError::Gltf { .. }),
                        "patched cut at {cut}: {e}"
                    );
                }
            }
        }
        // A BIN chunk shorter than the buffer it holds is a missing buffer; the header lengths
        // patched to match, so only the buffer length is wrong.
        let mut doc = Doc::quad();
        doc.json["buffers"][0]["byteLength"] = json!(doc.bin.len() + 64);
        let glb = doc.glb();
        let e = import_gltf_bytes(&glb, None, Path::new("short.glb"), &Budget::default()).unwrap_err();
        assert!(matches!(e, SceneError::MissingBuffer { buffer: 0, .. }), "{e}");
    }

    #[test]
    fn out_of_range_vertex_index_is_invalid_index() {
        let doc = Doc::triangles(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[0, 1, 7]);
        let e = import(&doc).unwrap_err();
        assert!(matches!(e, SceneError::InvalidIndex { index: 7, count: 3, .. }), "{e}");
        // An attribute naming an accessor that does not exist (the validator itself would
        // index out of bounds on this one).
        let mut doc = Doc::quad();
        doc.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(99);
        let e = import(&doc).unwrap_err();
        assert_clean_error(&e);
        assert!(matches!(e, SceneError::InvalidIndex { index: 99, .. }), "{e}");
        // Other dangling references are the validator's.
        let mut doc = Doc::quad();
        doc.json["nodes"][0]["mesh"] = json!(5);
        let e = import(&doc).unwrap_err();
        assert!(matches!(e, SceneError::Gltf { .. }), "{e}");
    }

    #[test]
    fn nan_and_infinite_values_are_non_finite() {
        let doc = Doc::triangles(&[[0.0; 3], [f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]], &[0, 1, 2]);
        let e = import(&doc).unwrap_err();
        assert!(matches!(e, SceneError::NonFinite { .. }), "{e}");
        assert!(e.to_string().contains("POSITION element 1"), "{e}");
        // Infinite normals.
        let mut doc = Doc::quad();
        let n: Vec<u8> = (0..4).flat_map(|_| [0.0f32, f32::INFINITY, 0.0]).flat_map(|f| f.to_le_bytes()).collect();
        let v = doc.add_view(&n);
        let a = doc.add_accessor(json!({ "bufferView": v, "componentType": 5126, "count": 4, "type": "VEC3" }));
        doc.json["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = json!(a);
        assert!(matches!(import(&doc).unwrap_err(), SceneError::NonFinite { .. }));
        // A node scale that overflows f32 (JSON has no NaN; 1e39 reads as infinity).
        let mut doc = Doc::quad();
        doc.json["nodes"][0]["scale"] = json!([1e39, 1.0, 1.0]);
        let e = import(&doc).unwrap_err();
        assert!(matches!(e, SceneError::NonFinite { .. }), "{e}");
    }

    #[test]
    fn missing_external_buffer_is_missing_buffer() {
        let dir = temp_dir("missing_buffer");
        let mut doc = Doc::quad();
        doc.json["buffers"][0]["uri"] = json!("quad.bin");
        let path = dir.join("quad.gltf");
        std::fs::write(&path, doc.json.to_string()).unwrap();
        let e = import_gltf(&path, &Budget::default()).unwrap_err();
        assert!(matches!(e, SceneError::MissingBuffer { buffer: 0, .. }), "{e}");
        assert!(e.to_string().contains("quad.bin"), "{e}");
        // With the file present (and a percent-encoded name) it loads.
        doc.json["buffers"][0]["uri"] = json!("quad%20data.bin");
        std::fs::write(&path, doc.json.to_string()).unwrap();
        std::fs::write(dir.join("quad data.bin"), &doc.bin).unwrap();
        assert_eq!(import_gltf(&path, &Budget::default()).unwrap().mesh.triangles.len(), 2);
        // A buffer file shorter than its byteLength.
        std::fs::write(dir.join("quad data.bin"), &doc.bin[..10]).unwrap();
        assert!(matches!(import_gltf(&path, &Budget::default()), Err(SceneError::MissingBuffer { .. })));
        // Remote URIs are not fetched.
        doc.json["buffers"][0]["uri"] = json!("https://example.com/quad.bin");
        std::fs::write(&path, doc.json.to_string()).unwrap();
        assert!(matches!(import_gltf(&path, &Budget::default()), Err(SceneError::Unsupported { .. })));
        // The glTF file itself missing.
        assert!(matches!(import_gltf(&dir.join("nope.gltf"), &Budget::default()), Err(SceneError::Io { .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn absurd_sizes_are_too_large() {
        // A count far beyond the scene limits: refused before allocating.
        let mut doc = Doc::quad();
        doc.json["accessors"][0]["count"] = json!(4_000_000_000u64);
        let e = import(&doc).unwrap_err();
        assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
        // A count within the limits but beyond the buffer view.
        let mut doc = Doc::quad();
        doc.json["accessors"][1]["count"] = json!(600);
        let e = import(&doc).unwrap_err();
        assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
        // A view past the end of its buffer, and one whose end overflows.
        let mut doc = Doc::quad();
        doc.json["bufferViews"][1]["byteLength"] = json!(1 << 20);
        assert!(matches!(import(&doc).unwrap_err(), SceneError::TooLarge { .. }));
        let mut doc = Doc::quad();
        doc.json["bufferViews"][1]["byteOffset"] = json!(u64::MAX - 3);
        let e = import(&doc).unwrap_err();
        assert_clean_error(&e);
        // A byte stride smaller than the element.
        let mut doc = Doc::quad();
        doc.json["bufferViews"][0]["byteStride"] = json!(4);
        let e = import(&doc).unwrap_err();
        assert_clean_error(&e);
        assert!(matches!(e, SceneError::Gltf { .. } | SceneError::TooLarge { .. }), "{e}");
        // The scene budget: a mesh over what is left.
        let small = Budget { triangles: 1, ..Budget::default() };
        let e = import_gltf_bytes(Doc::quad().gltf_text().as_bytes(), None, Path::new("q"), &small).unwrap_err();
        assert!(matches!(e, SceneError::TooLarge { .. }), "{e}");
    }

    #[test]
    fn node_cycles_and_shared_children_are_refused() {
        let mut doc = Doc::quad();
        doc.json["nodes"] = json!([{ "children": [1] }, { "children": [0], "mesh": 0 }]);
        let e = import(&doc).unwrap_err();
        assert_clean_error(&e);
        assert!(matches!(e, SceneError::Gltf { .. }), "{e}");
        doc.json["nodes"] = json!([{ "children": [0] }]);
        assert!(matches!(import(&doc).unwrap_err(), SceneError::Gltf { .. }));
        // A diamond: 2 parents share a child. Exponential blow-up if it were followed.
        doc.json["nodes"] = json!([{ "children": [1, 2] }, { "children": [3] }, { "children": [3] }, { "mesh": 0 }]);
        assert!(matches!(import(&doc).unwrap_err(), SceneError::Gltf { .. }));
        // A deep (but valid) chain beyond the depth cap.
        let chain: Vec<_> =
            (0..400).map(|i| if i < 399 { json!({ "children": [i + 1] }) } else { json!({ "mesh": 0 }) }).collect();
        doc.json["nodes"] = json!(chain);
        assert!(matches!(import(&doc).unwrap_err(), SceneError::Gltf { .. }));
        // Without scenes, parentless nodes are the roots.
        doc.json["nodes"] = json!([{ "children": [1] }, { "mesh": 0 }]);
        doc.json.as_object_mut().unwrap().remove("scenes");
        doc.json.as_object_mut().unwrap().remove("scene");
        assert_eq!(import(&doc).unwrap().mesh.triangles.len(), 2);
    }

    #[test]
    fn unsupported_and_malformed_documents() {
        let mut doc = Doc::quad();
        doc.json["extensionsUsed"] = json!(["KHR_draco_mesh_compression"]);
        doc.json["extensionsRequired"] = json!(["KHR_draco_mesh_compression"]);
        assert!(matches!(import(&doc).unwrap_err(), SceneError::Unsupported { .. }));
        for text in ["", "{", "[]", "{\"asset\": {\"version\": \"2.0\"}, \"nodes\": 5}", "\u{0}\u{1}garbage"] {
            let e = import_text(text).unwrap_err();
            assert_clean_error(&e);
            assert!(matches!(e, SceneError::Gltf { .. }), "{text:?}: {e}");
        }
        // Indices that are not a whole number of triangles.
        let doc = Doc::triangles(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[0, 1, 2, 0]);
        assert!(matches!(import(&doc).unwrap_err(), SceneError::Gltf { .. }));
        // Float indices.
        let mut doc = Doc::quad();
        doc.json["accessors"][1]["componentType"] = json!(5126);
        let e = import(&doc).unwrap_err();
        assert!(matches!(e, SceneError::Gltf { .. }), "{e}");
    }

    /// Deterministic byte-flipping over a small GLB: every outcome is Ok or a checked error,
    /// never a panic (caught or not).
    #[test]
    fn corrupted_glb_bytes_never_panic() {
        let mut doc = Doc::quad();
        let n: Vec<u8> = (0..4).flat_map(|_| [0.0f32, 1.0, 0.0]).flat_map(|f| f.to_le_bytes()).collect();
        let v = doc.add_view(&n);
        let a = doc.add_accessor(json!({ "bufferView": v, "componentType": 5126, "count": 4, "type": "VEC3" }));
        doc.json["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = json!(a);
        let glb = doc.glb();
        let mut state = 0x2545F4914F6CDD1Du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for _ in 0..3000 {
            let mut bytes = glb.clone();
            for _ in 0..(1 + next() % 4) {
                let i = (next() % bytes.len() as u64) as usize;
                bytes[i] = match next() % 4 {
                    0 => 0xff,
                    1 => 0,
                    2 => bytes[i] ^ (1 << (next() % 8)),
                    _ => b"0123456789[]{},\"e-"[(next() % 18) as usize],
                };
            }
            if let Err(e) = import_gltf_bytes(&bytes, None, Path::new("fuzz.glb"), &Budget::default()) {
                assert_clean_error(&e);
            }
        }
    }

    #[test]
    fn base64_round_trip() {
        for len in 0..20 {
            let bytes: Vec<u8> = (0..len).map(|i| (i * 37 + 11) as u8).collect();
            assert_eq!(base64_decode(&base64(&bytes)).unwrap(), bytes);
        }
        assert!(base64_decode("ab$d").is_none());
        assert!(base64_decode("a").is_none());
        assert_eq!(percent_decode("a%20b").as_deref(), Some("a b"));
        assert!(percent_decode("%zz").is_none());
        assert!(percent_decode("%FF").is_none());
        assert!(percent_decode("%2").is_none());
    }
}
