//! The secondary stage: one bounce of reflection or refraction seen through the thin lens, traced
//! against layered images from virtual viewpoints, one per cluster of specular pixels (the
//! paper's sections 3.2 to 3.4; engine/ARCHITECTURE.md).
//!
//! Place in the frame: after the primary layers. `classify` finds the specular pixels of the
//! camera's layer 0, bins them by the polyhedron face of their specular direction, runs k-means
//! on position inside each face and sets each cluster's virtual viewpoint, all on the GPU; its
//! table (`ClusterHeader` + `GpuCluster`s, glsl/common/clusters.glsl) is what the per-cluster
//! passes bind. This file holds the host mirrors of that table and of its membership rule.

pub mod bounces;
pub mod classify;
pub mod culls;
pub mod frame;
pub mod trace;

use bytemuck::{Pod, Zeroable};
use glam::{Vec3, Vec4};

pub use crate::settings::{ClusterSettings, Polyhedron, MAX_CLUSTERS};

/// `ClusterHeader::polyhedron` of the dodecahedron (12 faces; the paper's).
pub const POLY_DODECAHEDRON: u32 = 0;
/// `ClusterHeader::polyhedron` of the hexahedron (6 faces).
pub const POLY_HEXAHEDRON: u32 = 1;
/// `ClusterHeader::polyhedron` of no polyhedron: plain k-means over position and direction.
pub const POLY_NONE: u32 = 2;
/// `GpuCluster::info` bit: some member is a mirror (a reflected ray).
pub const CLUSTER_REFLECT: u32 = 1;
/// `GpuCluster::info` bit: some member is a refractor (a refracted ray).
pub const CLUSTER_REFRACT: u32 = 2;
/// A pixel's cluster when it has none (not specular, or its direction found no cluster).
pub const NO_CLUSTER: u32 = u32::MAX;

/// Mirrors `Cluster` (std430, 112 bytes) in glsl/common/clusters.glsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCluster {
    /// xyz: the virtual viewpoint; w: near plane depth along forward (cull 1).
    pub eye: [f32; 4],
    /// xyz: view direction, the mean specular direction; w: tan(fov / 2).
    pub forward: [f32; 4],
    /// xyz; w: cos of the largest angle between a member's direction and forward (cull 3).
    pub right: [f32; 4],
    /// xyz: unit up of the virtual view; w unused.
    pub up: [f32; 4],
    /// xyz: the k-means centre (world); w: member pixel count.
    pub center: [f32; 4],
    /// xyz: the k-means centre's direction (the members' mean, not normalised).
    pub mean_dir: [f32; 4],
    /// x: polyhedron face; y: CLUSTER_* bits of its members.
    pub info: [u32; 4],
}

/// Mirrors `ClusterHeader` (std430, 16 bytes) in glsl/common/clusters.glsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ClusterHeader {
    /// Clusters in the table.
    pub count: u32,
    /// `POLY_*` code of the polyhedron whose faces partition the directions.
    pub polyhedron: u32,
    /// `POLY_NONE`: positions are divided by this before mixing with directions.
    pub scene_scale: f32,
    /// `POLY_NONE`: weight of the direction term against the position term.
    pub dir_weight: f32,
}

/// Byte offset of the clusters in the table buffer: after the header and the 16 words of
/// `face_first` (glsl/common/clusters.glsl).
pub const CLUSTERS_OFFSET: u64 = 16 + 64;

/// Bytes of the table buffer: the header, the faces' first clusters, then `MAX_CLUSTERS` clusters.
pub const TABLE_BYTES: u64 = CLUSTERS_OFFSET + MAX_CLUSTERS as u64 * std::mem::size_of::<GpuCluster>() as u64;

impl Polyhedron {
    /// The polyhedron's `POLY_*` code, as the shaders read it.
    pub fn code(self) -> u32 {
        match self {
            Polyhedron::Dodecahedron => POLY_DODECAHEDRON,
            Polyhedron::Hexahedron => POLY_HEXAHEDRON,
            Polyhedron::None => POLY_NONE,
        }
    }

    /// The polyhedron of a `POLY_*` code (unknown codes read as the dodecahedron).
    pub fn from_code(code: u32) -> Self {
        match code {
            POLY_HEXAHEDRON => Polyhedron::Hexahedron,
            POLY_NONE => Polyhedron::None,
            _ => Polyhedron::Dodecahedron,
        }
    }

    /// Faces of the polyhedron (1 for `None`: one group of all directions).
    pub fn faces(self) -> u32 {
        match self {
            Polyhedron::Dodecahedron => 12,
            Polyhedron::Hexahedron => 6,
            Polyhedron::None => 1,
        }
    }

    /// Unit face normals (empty for `None`).
    pub fn normals(self) -> &'static [[f32; 3]] {
        match self {
            Polyhedron::Dodecahedron => &DODECA_NORMALS,
            Polyhedron::Hexahedron => &HEXA_NORMALS,
            Polyhedron::None => &[],
        }
    }
}

// The same decimal constants as clusters.glsl, so that both round to the same f32.
#[allow(clippy::excessive_precision, clippy::inconsistent_digit_grouping)]
const DODECA_A: f32 = 0.5257311121;
#[allow(clippy::excessive_precision, clippy::inconsistent_digit_grouping)]
const DODECA_B: f32 = 0.8506508084;

/// The dodecahedron's face normals, in the order of `DODECA_NORMALS` in clusters.glsl.
pub const DODECA_NORMALS: [[f32; 3]; 12] = [
    [0.0, DODECA_A, DODECA_B],
    [0.0, DODECA_A, -DODECA_B],
    [0.0, -DODECA_A, DODECA_B],
    [0.0, -DODECA_A, -DODECA_B],
    [DODECA_A, DODECA_B, 0.0],
    [DODECA_A, -DODECA_B, 0.0],
    [-DODECA_A, DODECA_B, 0.0],
    [-DODECA_A, -DODECA_B, 0.0],
    [DODECA_B, 0.0, DODECA_A],
    [-DODECA_B, 0.0, DODECA_A],
    [DODECA_B, 0.0, -DODECA_A],
    [-DODECA_B, 0.0, -DODECA_A],
];

/// The hexahedron's face normals, in the order of `HEXA_NORMALS` in clusters.glsl.
pub const HEXA_NORMALS: [[f32; 3]; 6] =
    [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]];

/// Host mirror of `polyhedron_face` in clusters.glsl: argmax of n_i . d, ties to the lowest
/// index, from the sums `dodecahedron_face` and `hexahedron_face` spell out (f32 arithmetic
/// without fused multiply-adds, as the shader's `precise`: the same bits on host and device). A
/// NaN component gives face 0.
pub fn polyhedron_face(d: Vec3, poly: Polyhedron) -> u32 {
    let nan = (d.x + d.y + d.z).is_nan();
    let f = match poly {
        Polyhedron::None => return 0,
        Polyhedron::Dodecahedron => {
            let (a, b) = (DODECA_A, DODECA_B);
            let (s0, t0) = (a * d.y + b * d.z, a * d.y - b * d.z);
            let (s1, t1) = (a * d.x + b * d.y, a * d.x - b * d.y);
            let (s2, t2) = (b * d.x + a * d.z, b * d.x - a * d.z);
            let (m0, m1, m2) = (s0.abs().max(t0.abs()), s1.abs().max(t1.abs()), s2.abs().max(t2.abs()));
            let pick = |v: [f32; 4], m: f32, first: u32| first + v.iter().position(|&x| x == m).unwrap_or(3) as u32;
            let f0 = pick([s0, t0, -t0, -s0], m0, 0);
            let f1 = pick([s1, t1, -t1, -s1], m1, 4);
            let f2 = pick([s2, -t2, t2, -s2], m2, 8);
            if m0 >= m1 && m0 >= m2 {
                f0
            } else if m1 >= m2 {
                f1
            } else {
                f2
            }
        }
        Polyhedron::Hexahedron => {
            let m = d.abs();
            let (fx, fy, fz) = (if d.x == m.x { 0 } else { 1 }, if d.y == m.y { 2 } else { 3 }, if d.z == m.z { 4 } else { 5 });
            if m.x >= m.y && m.x >= m.z {
                fx
            } else if m.y >= m.z {
                fy
            } else {
                fz
            }
        }
    };
    if nan {
        0
    } else {
        f
    }
}

/// Host mirror of `cluster_distance2` in clusters.glsl.
pub fn distance2(a: Vec3, b: Vec3) -> f32 {
    let (x, y, z) = (a.x - b.x, a.y - b.y, a.z - b.z);
    x * x + y * y + z * z
}

/// Host mirror of `assign_cluster` in clusters.glsl: the cluster of `clusters` (the first
/// `header.count` of a table) that owns specular point `p` with specular direction `d`.
pub fn assign_cluster(p: Vec3, d: Vec3, header: &ClusterHeader, clusters: &[GpuCluster]) -> u32 {
    let n = (header.count.min(MAX_CLUSTERS) as usize).min(clusters.len());
    if n == 0 {
        return NO_CLUSTER;
    }
    let center = |c: &GpuCluster| Vec4::from(c.center).truncate();
    let nearest = |filter: &dyn Fn(&GpuCluster) -> bool, metric: &dyn Fn(&GpuCluster) -> f32| {
        let mut best = NO_CLUSTER;
        let mut best_d = 0.0f32;
        for (i, c) in clusters[..n].iter().enumerate() {
            if !filter(c) {
                continue;
            }
            let m = metric(c);
            if best == NO_CLUSTER || m < best_d {
                best = i as u32;
                best_d = m;
            }
        }
        best
    };
    let poly = Polyhedron::from_code(header.polyhedron);
    if header.polyhedron == POLY_NONE {
        let k = header.dir_weight * header.scene_scale * header.scene_scale;
        return nearest(&|_| true, &|c| distance2(p, center(c)) + k * distance2(d, Vec4::from(c.mean_dir).truncate()));
    }
    let face = polyhedron_face(d, poly);
    let best = nearest(&|c| c.info[0] == face, &|c| distance2(p, center(c)));
    if best != NO_CLUSTER {
        return best;
    }
    nearest(&|_| true, &|c| distance2(p, center(c)))
}

/// A cluster as the host reads it back: `GpuCluster`'s fields by name.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterInfo {
    /// The virtual viewpoint, world space.
    pub eye: Vec3,
    /// Near plane: view depth of the nearest member (rounded down by 1e-4 of itself).
    pub near: f32,
    /// View direction: the members' mean specular direction.
    pub forward: Vec3,
    /// tan(field of view / 2) of the square virtual view.
    pub tan_half_fov: f32,
    /// Unit right of the virtual view.
    pub right: Vec3,
    /// cos of the largest angle between a member's specular direction and `forward`.
    pub cos_max_angle: f32,
    /// Unit up of the virtual view.
    pub up: Vec3,
    /// The k-means centre that `assign_cluster` measures from.
    pub center: Vec3,
    /// Member pixels.
    pub members: u32,
    /// The k-means centre's direction (the members' mean, not normalised).
    pub mean_dir: Vec3,
    /// Polyhedron face the cluster belongs to.
    pub face: u32,
    /// CLUSTER_REFLECT / CLUSTER_REFRACT bits of the members.
    pub kinds: u32,
}

impl From<&GpuCluster> for ClusterInfo {
    fn from(c: &GpuCluster) -> Self {
        let v = |a: [f32; 4]| Vec4::from(a).truncate();
        ClusterInfo {
            eye: v(c.eye),
            near: c.eye[3],
            forward: v(c.forward),
            tan_half_fov: c.forward[3],
            right: v(c.right),
            cos_max_angle: c.right[3],
            up: v(c.up),
            center: v(c.center),
            members: c.center[3] as u32,
            mean_dir: v(c.mean_dir),
            face: c.info[0],
            kinds: c.info[1],
        }
    }
}

impl ClusterInfo {
    /// The square view of the cluster's virtual viewpoint at `size` x `size` pixels, near plane
    /// at its nearest member (cull 1), for `PrimaryLayers`.
    pub fn raster_view(&self, size: u32) -> crate::primary::RasterView {
        crate::primary::RasterView {
            eye: self.eye,
            forward: self.forward,
            up: self.up,
            tan_half_fovy: self.tan_half_fov,
            aspect: 1.0,
            near: self.near,
            width: size,
            height: size,
        }
    }

    /// Where world point `p` falls in the cluster's view: (x / depth, y / depth) over tan(fov/2),
    /// in [-1, 1] inside the frustum, and the view depth.
    pub fn project(&self, p: Vec3) -> (f32, f32, f32) {
        let q = p - self.eye;
        let z = q.dot(self.forward);
        (q.dot(self.right) / (z * self.tan_half_fov), q.dot(self.up) / (z * self.tan_half_fov), z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cluster_table_matches_the_shader() {
        assert_eq!(std::mem::size_of::<GpuCluster>(), 112);
        assert_eq!(std::mem::size_of::<ClusterHeader>(), 16);
        crate::assert_block_layout!(
            "secondary/classify_assign.comp",
            "Cluster",
            GpuCluster,
            [eye, forward, right, up, center, mean_dir, info]
        );
        crate::assert_block_layout!(
            "secondary/classify_assign.comp",
            "ClusterHeader",
            ClusterHeader,
            [count, polyhedron, scene_scale, dir_weight]
        );
        let words = crate::vk::shaders::compile_with_names("secondary/classify_assign.comp").unwrap();
        let table = crate::vk::reflect::block_offsets(&words, "ClusterTable").unwrap();
        assert_eq!(
            table,
            vec![("cluster_header".to_string(), 0), ("face_first".to_string(), 16), ("clusters".to_string(), CLUSTERS_OFFSET as u32)]
        );
    }

    #[test]
    fn the_normals_are_unit_and_adjacent_faces_meet_at_one_over_sqrt5() {
        for n in DODECA_NORMALS {
            assert!((Vec3::from(n).length() - 1.0).abs() < 1e-6);
        }
        let mut adjacent = 0;
        for (i, a) in DODECA_NORMALS.iter().enumerate() {
            for b in &DODECA_NORMALS[i + 1..] {
                let k = Vec3::from(*a).dot(Vec3::from(*b));
                if (k - 1.0 / 5f32.sqrt()).abs() < 1e-5 {
                    adjacent += 1;
                }
            }
        }
        assert_eq!(adjacent, 30, "a dodecahedron has 30 edges");
    }

    #[test]
    fn settings_are_checked() {
        assert!(ClusterSettings::default().validate().is_ok());
        assert!(ClusterSettings { target_clusters: 0, ..Default::default() }.validate().is_err());
        assert!(ClusterSettings { target_clusters: 65, ..Default::default() }.validate().is_err());
        assert!(ClusterSettings { max_per_face: 6, ..Default::default() }.validate().is_err());
        assert!(ClusterSettings { fov_degrees: 180.0, ..Default::default() }.validate().is_err());
        assert!(ClusterSettings { dir_weight: f32::NAN, ..Default::default() }.validate().is_err());
        assert_eq!("hexahedron".parse::<Polyhedron>().unwrap(), Polyhedron::Hexahedron);
    }
}
