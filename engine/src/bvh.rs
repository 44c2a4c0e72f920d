//! Binned SAH bounding volume hierarchy over the scene's triangles, built on the host.
//!
//! Place in the frame: the reference (ground-truth) tracer and autofocus. The tree is built once
//! per scene here, uploaded as `bvh_nodes[]` (`BvhNode`, mirrored in `glsl/common/scene.glsl`)
//! with the triangle arrays permuted into BVH order (`Bvh::order`), and traversed on the GPU by
//! `glsl/common/bvh.glsl`. `Bvh::intersect` is the same traversal and the same ray/triangle test
//! on the host: tests check it against brute force, and autofocus uses it to find the depth under
//! a pixel without a GPU round trip.
//!
//! Invariants that the GLSL relies on (tested below):
//! - node 0 is the root; an interior node (`count == 0`) has its two children at `first` and
//!   `first + 1`, both after it in the array;
//! - a leaf holds `1..=MAX_LEAF` triangles, `[first, first + count)` in BVH order, and every
//!   triangle is in exactly one leaf;
//! - no leaf is deeper than `MAX_DEPTH` (root at depth 0), so a traversal stack of `MAX_DEPTH`
//!   entries never overflows (`BVH_STACK_SIZE` in bvh.glsl);
//! - the empty BVH is a single node with inverted bounds (`bmin = +MAX`, `bmax = -MAX`) that the
//!   sign-selected slab test always misses, so it never hits and never reaches its (absent)
//!   children.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

/// Deepest leaf the builder makes (root at depth 0). The GPU traversal stack holds this many
/// entries: at a node of depth d the stack holds at most d far children, one per ancestor.
pub const MAX_DEPTH: u32 = 64;

/// Most triangles in a leaf. Leaves of up to `LEAF_SIZE` triangles are always accepted; larger
/// ones only where the SAH finds splitting no cheaper, and never larger than this. bvh.glsl clamps
/// a leaf's count to it, which bounds the work of a hostile node array.
pub const MAX_LEAF: u32 = 8;

/// Leaf size below which nodes are never split.
const LEAF_SIZE: usize = 4;

/// Bins over the centroid bounds, per axis.
const BINS: usize = 16;

/// SAH costs relative to one ray/triangle test.
const COST_TRAVERSAL: f32 = 1.0;
const COST_INTERSECT: f32 = 1.0;

/// Below this many triangles a subtree is built on the current thread.
const PARALLEL_THRESHOLD: usize = 64 * 1024;

/// One BVH node. Mirrors `BvhNode` in `glsl/common/scene.glsl` (std430, 32 bytes).
///
/// `count == 0`: interior, children at `first` and `first + 1`.
/// `count > 0`: leaf over triangles `[first, first + count)` in BVH order.
#[repr(C)]
#[derive(Pod, Zeroable, Clone, Copy, Debug, PartialEq)]
pub struct BvhNode {
    pub bmin: [f32; 3],
    pub first: u32,
    pub bmax: [f32; 3],
    pub count: u32,
}

impl BvhNode {
    pub fn is_leaf(&self) -> bool {
        self.count > 0
    }
}

/// A built hierarchy.
#[derive(Clone, Debug, Default)]
pub struct Bvh {
    /// Node 0 is the root. Never empty (see the module doc for the empty BVH).
    pub nodes: Vec<BvhNode>,
    /// `order[i]` is the original scene triangle index of the triangle at BVH position i.
    pub order: Vec<u32>,
}

/// The closest intersection of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter: the hit point is `origin + t * dir` (not normalised by |dir|).
    pub t: f32,
    /// Triangle index in BVH order (`Bvh::order[tri]` is the scene's index).
    pub tri: u32,
    /// Barycentrics: the point is `(1 - u - v) * p0 + u * p1 + v * p2`.
    pub u: f32,
    pub v: f32,
}

/// Bounds of one triangle and its centroid (of the bounds), the builder's working set.
#[derive(Clone, Copy)]
struct PrimRef {
    lo: Vec3,
    hi: Vec3,
    c: Vec3,
    index: u32,
}

#[derive(Clone, Copy)]
struct Aabb {
    lo: Vec3,
    hi: Vec3,
}

impl Aabb {
    const EMPTY: Aabb = Aabb { lo: Vec3::splat(f32::MAX), hi: Vec3::splat(-f32::MAX) };

    fn grow(&mut self, lo: Vec3, hi: Vec3) {
        self.lo = self.lo.min(lo);
        self.hi = self.hi.max(hi);
    }

    fn union(a: Aabb, b: Aabb) -> Aabb {
        Aabb { lo: a.lo.min(b.lo), hi: a.hi.max(b.hi) }
    }

    /// Half the surface area; 0 for an empty or inverted box.
    fn half_area(&self) -> f32 {
        let d = (self.hi - self.lo).max(Vec3::ZERO);
        d.x * d.y + d.y * d.z + d.z * d.x
    }
}

/// Bounds of a range of references and of their centroids, in one pass.
fn range_bounds(prims: &[PrimRef]) -> (Aabb, Aabb) {
    let mut b = Aabb::EMPTY;
    let mut c = Aabb::EMPTY;
    for p in prims {
        b.grow(p.lo, p.hi);
        c.grow(p.c, p.c);
    }
    (b, c)
}

fn ceil_log2(n: usize) -> u32 {
    if n <= 1 {
        0
    } else {
        usize::BITS - (n - 1).leading_zeros()
    }
}

/// How a node's references are divided.
enum Split {
    Leaf,
    /// References whose bin on `axis` is below `bin` go left.
    Binned { axis: usize, bin: usize, cmin: f32, scale: f32 },
    /// Halves by centroid along `axis` (the fallback: identical centroids, or depth running out).
    Median { axis: usize },
}

/// Bin of a centroid coordinate. Used both when counting and when partitioning, with the same
/// arithmetic, so that the partition has exactly the counted sizes. NaN maps to bin 0.
#[inline]
fn bin_of(c: f32, cmin: f32, scale: f32) -> usize {
    (((c - cmin) * scale) as usize).min(BINS - 1)
}

fn choose_split(prims: &[PrimRef], bounds: &Aabb, cbounds: &Aabb, depth: u32) -> Split {
    let n = prims.len();
    if n <= LEAF_SIZE {
        return Split::Leaf;
    }
    let extent = cbounds.hi - cbounds.lo;
    let widest = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    // Depth budget: halving needs ceil(log2 n) more levels to reach single triangles. Once the
    // levels left are no more than that, only median splits keep every leaf within MAX_DEPTH.
    if ceil_log2(n) >= MAX_DEPTH - depth {
        return Split::Median { axis: widest };
    }

    #[derive(Clone, Copy)]
    struct Bin {
        b: Aabb,
        n: u32,
    }
    let mut best: Option<(f32, usize, usize, f32, f32)> = None; // cost, axis, bin, cmin, scale
    for axis in 0..3 {
        let (cmin, cmax) = (cbounds.lo[axis], cbounds.hi[axis]);
        let ext = cmax - cmin;
        // Zero, inverted or non-finite extent: every centroid would land in one bin.
        if !ext.is_finite() || ext <= 0.0 {
            continue;
        }
        // Slightly under BINS / ext so that the largest centroid falls in the last bin.
        let scale = BINS as f32 * (1.0 - 1e-6) / ext;
        let mut bins = [Bin { b: Aabb::EMPTY, n: 0 }; BINS];
        for p in prims {
            let bin = &mut bins[bin_of(p.c[axis], cmin, scale)];
            bin.b.grow(p.lo, p.hi);
            bin.n += 1;
        }
        // Sweep from the right, then from the left: cost of the plane after bin i.
        let mut right_cost = [0.0f32; BINS];
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0u32;
        for i in (1..BINS).rev() {
            acc = Aabb::union(acc, bins[i].b);
            cnt += bins[i].n;
            right_cost[i - 1] = if cnt > 0 { acc.half_area() * cnt as f32 } else { f32::NAN };
        }
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0u32;
        for i in 0..BINS - 1 {
            acc = Aabb::union(acc, bins[i].b);
            cnt += bins[i].n;
            let nr = n as u32 - cnt;
            if cnt == 0 || nr == 0 {
                continue;
            }
            let cost = acc.half_area() * cnt as f32 + right_cost[i];
            // `<` is false for NaN costs (non-finite geometry): such planes are never chosen.
            if best.map_or(cost.is_finite(), |b| cost < b.0) {
                best = Some((cost, axis, i + 1, cmin, scale));
            }
        }
    }

    let area = bounds.half_area();
    match best {
        Some((cost, axis, bin, cmin, scale)) => {
            let split_cost = COST_TRAVERSAL * area + COST_INTERSECT * cost;
            let leaf_cost = COST_INTERSECT * n as f32 * area;
            // A NaN cost (non-finite geometry) is not cheaper: a leaf where one is allowed.
            let split_cheaper = split_cost < leaf_cost;
            if n <= MAX_LEAF as usize && !split_cheaper {
                Split::Leaf
            } else {
                Split::Binned { axis, bin, cmin, scale }
            }
        }
        None if n <= MAX_LEAF as usize => Split::Leaf,
        None => Split::Median { axis: widest },
    }
}

/// Reorders `prims` so that the left child's references come first; returns their number.
/// Both sides are non-empty.
fn partition(prims: &mut [PrimRef], split: &Split) -> usize {
    match *split {
        Split::Leaf => unreachable!(),
        Split::Binned { axis, bin, cmin, scale } => {
            let mut i = 0;
            let mut j = prims.len();
            while i < j {
                if bin_of(prims[i].c[axis], cmin, scale) < bin {
                    i += 1;
                } else {
                    j -= 1;
                    prims.swap(i, j);
                }
            }
            debug_assert!(i > 0 && i < prims.len());
            i
        }
        Split::Median { axis } => {
            let mid = prims.len() / 2;
            prims.select_nth_unstable_by(mid, |a, b| a.c[axis].total_cmp(&b.c[axis]));
            mid
        }
    }
}

/// A subtree under construction: nodes numbered from 0 (its root), leaf `first` relative to the
/// subtree's first reference. `graft` shifts both when it is appended to its parent tree.
struct Subtree {
    nodes: Vec<BvhNode>,
}

fn node_of(b: &Aabb) -> BvhNode {
    BvhNode { bmin: b.lo.to_array(), first: 0, bmax: b.hi.to_array(), count: 0 }
}

/// Builds the subtree over `prims` (whose root is at `depth`), splitting off large subtrees
/// to a second thread while `threads > 1`.
fn build_subtree(prims: &mut [PrimRef], depth: u32, threads: usize) -> Subtree {
    struct Task {
        node: usize,
        start: usize,
        end: usize,
        depth: u32,
    }
    let (b, _) = range_bounds(prims);
    let mut nodes = vec![node_of(&b)];
    nodes.reserve(prims.len() / 2);
    let mut stack = vec![Task { node: 0, start: 0, end: prims.len(), depth }];
    // Subtrees handed to the other thread: (node to graft at, reference offset, join handle).
    let mut deferred: Vec<(usize, usize, Subtree)> = Vec::new();
    std::thread::scope(|scope| {
        let mut handles = Vec::new();
        // Split `prims` lazily: each spawned job takes a disjoint sub-slice. Handing out disjoint
        // ranges from one `&mut` needs the raw pointer; ranges come from a partition of
        // [0, len) (tasks never overlap), so the slices are disjoint.
        let base = prims.as_mut_ptr();
        let len = prims.len();
        let mut spawn_budget = threads.saturating_sub(1);
        while let Some(task) = stack.pop() {
            debug_assert!(task.end <= len);
            // SAFETY: tasks cover disjoint ranges of `prims` (children partition their parent's
            // range, and a range is handed to at most one task or thread).
            let range = unsafe { std::slice::from_raw_parts_mut(base.add(task.start), task.end - task.start) };
            if spawn_budget > 0 && range.len() >= PARALLEL_THRESHOLD && task.node != 0 {
                spawn_budget -= 1;
                let d = task.depth;
                let (node, start) = (task.node, task.start);
                handles.push((node, start, scope.spawn(move || build_subtree(range, d, 1))));
                continue;
            }
            let (bounds, cbounds) = range_bounds(range);
            let split = choose_split(range, &bounds, &cbounds, task.depth);
            if let Split::Leaf = split {
                let n = &mut nodes[task.node];
                n.first = task.start as u32;
                n.count = (task.end - task.start) as u32;
                continue;
            }
            let mid = task.start + partition(range, &split);
            let first = nodes.len();
            let (lb, _) = range_bounds(&range[..mid - task.start]);
            let (rb, _) = range_bounds(&range[mid - task.start..]);
            nodes.push(node_of(&lb));
            nodes.push(node_of(&rb));
            nodes[task.node].first = first as u32;
            // Larger child last, so that it is split first and a big subtree reaches the other
            // thread early.
            let (l, r) = (
                Task { node: first, start: task.start, end: mid, depth: task.depth + 1 },
                Task { node: first + 1, start: mid, end: task.end, depth: task.depth + 1 },
            );
            if l.end - l.start > r.end - r.start {
                stack.push(r);
                stack.push(l);
            } else {
                stack.push(l);
                stack.push(r);
            }
        }
        for (node, start, h) in handles {
            deferred.push((node, start, h.join().expect("BVH build thread panicked")));
        }
    });
    for (at, offset, sub) in deferred {
        graft(&mut nodes, at, offset as u32, sub);
    }
    Subtree { nodes }
}

/// Replaces node `at` by the root of `sub`, appending the rest of `sub` and shifting its child
/// and triangle indices.
fn graft(nodes: &mut Vec<BvhNode>, at: usize, tri_offset: u32, sub: Subtree) {
    let shift = nodes.len() as u32 - 1; // sub node k (k >= 1) goes to shift + k
    let fix = |mut n: BvhNode| {
        if n.count > 0 {
            n.first += tri_offset;
        } else {
            n.first += shift;
        }
        n
    };
    let mut it = sub.nodes.into_iter();
    let root = it.next().expect("subtree has a root");
    nodes[at] = fix(root);
    nodes.extend(it.map(fix));
}

impl Bvh {
    /// Builds the hierarchy over `tris` (scene order). Degenerate (zero-area) triangles are kept:
    /// they are never hit, but they stay in `order`, so BVH positions map one to one onto the
    /// scene's triangles. Non-finite vertices are tolerated (such triangles are never hit).
    pub fn build(tris: &[[Vec3; 3]]) -> Bvh {
        assert!(tris.len() < u32::MAX as usize, "more triangles than u32 indices");
        if tris.is_empty() {
            return Bvh {
                nodes: vec![BvhNode { bmin: [f32::MAX; 3], first: 0, bmax: [-f32::MAX; 3], count: 0 }],
                order: Vec::new(),
            };
        }
        let mut prims: Vec<PrimRef> = tris
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let lo = t[0].min(t[1]).min(t[2]);
                let hi = t[0].max(t[1]).max(t[2]);
                PrimRef { lo, hi, c: (lo + hi) * 0.5, index: i as u32 }
            })
            .collect();
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(8);
        let sub = build_subtree(&mut prims, 0, threads);
        let order = prims.iter().map(|p| p.index).collect();
        Bvh { nodes: sub.nodes, order }
    }

    /// `tris` (scene order) permuted into BVH order, as `intersect` and `tri_geometry[]` expect.
    pub fn ordered_geometry(&self, tris: &[[Vec3; 3]]) -> Vec<[Vec3; 3]> {
        self.order.iter().map(|&i| tris[i as usize]).collect()
    }

    /// Expected node visits and triangle tests of a ray through the root's box, by the surface
    /// area heuristic (each node's share of the root's area, times its cost): about the depth of
    /// the tree for a well-built one, about N for N triangles stacked where no split separates
    /// them. What the reference tracer sizes its submissions by.
    pub fn expected_cost(&self) -> f64 {
        let area = |n: &BvhNode| {
            let d = [0, 1, 2].map(|i| (n.bmax[i] - n.bmin[i]).max(0.0) as f64);
            d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
        };
        let Some(root) = self.nodes.first() else { return 1.0 };
        let root_area = area(root);
        if !(root_area > 0.0 && root_area.is_finite()) {
            // A flat or degenerate scene: every ray may meet every triangle.
            return self.nodes.iter().map(|n| n.count as f64).sum::<f64>().max(1.0);
        }
        let cost: f64 = self
            .nodes
            .iter()
            .map(|n| {
                let share = (area(n) / root_area).min(1.0);
                share * if n.is_leaf() { COST_INTERSECT as f64 * n.count as f64 } else { COST_TRAVERSAL as f64 }
            })
            .sum();
        cost.max(1.0)
    }

    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// Depth of the deepest leaf (root = 0).
    pub fn depth(&self) -> u32 {
        let mut max = 0;
        let mut stack = vec![(0usize, 0u32)];
        while let Some((i, d)) = stack.pop() {
            let n = &self.nodes[i];
            max = max.max(d);
            if n.count == 0 && !self.is_empty() {
                stack.push((n.first as usize, d + 1));
                stack.push((n.first as usize + 1, d + 1));
            }
        }
        max
    }

    /// Closest hit with t in (tmin, tmax). `tri_geometry` is in BVH order (`ordered_geometry`).
    /// The same traversal and ray/triangle test as `bvh_closest_hit` in bvh.glsl.
    pub fn intersect(&self, tri_geometry: &[[Vec3; 3]], origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Option<Hit> {
        self.traverse(tri_geometry, origin, dir, tmin, tmax, false)
    }

    /// Whether anything is hit with t in (tmin, tmax) (shadow / visibility rays; the tests
    /// check the traversal's early exit with it).
    #[cfg(test)]
    pub fn any_hit(&self, tri_geometry: &[[Vec3; 3]], origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> bool {
        self.traverse(tri_geometry, origin, dir, tmin, tmax, true).is_some()
    }

    fn traverse(
        &self,
        geom: &[[Vec3; 3]],
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        any: bool,
    ) -> Option<Hit> {
        let tri_count = geom.len().min(self.order.len());
        if tri_count == 0 || self.nodes.is_empty() {
            return None;
        }
        let ray = RayPre::new(origin, dir);
        let mut best = Hit { t: tmax, tri: u32::MAX, u: 0.0, v: 0.0 };
        ray_box(&ray, &self.nodes[0], tmin, best.t)?;
        let node_count = self.nodes.len();
        let mut stack = [0u32; MAX_DEPTH as usize];
        let mut sp = 0usize;
        let mut node = 0usize;
        // Each node is visited at most once in a well-formed tree; the cap only guards hostile
        // input, as on the GPU.
        let budget = 4 * node_count + 64;
        for _ in 0..budget {
            let n = &self.nodes[node];
            let mut next = None;
            if n.count > 0 {
                let first = n.first as usize;
                let end = (first + n.count.min(MAX_LEAF) as usize).min(tri_count);
                for (i, tri) in geom.iter().enumerate().take(end).skip(first) {
                    if let Some((t, u, v)) = ray_triangle(&ray, tri, tmin, best.t) {
                        best = Hit { t, tri: i as u32, u, v };
                        if any {
                            return Some(best);
                        }
                    }
                }
            } else {
                let c0 = n.first as usize;
                if c0 + 1 < node_count {
                    let h0 = ray_box(&ray, &self.nodes[c0], tmin, best.t);
                    let h1 = ray_box(&ray, &self.nodes[c0 + 1], tmin, best.t);
                    match (h0, h1) {
                        (Some(t0), Some(t1)) => {
                            let (near, far) = if t0 <= t1 { (c0, c0 + 1) } else { (c0 + 1, c0) };
                            if sp < stack.len() {
                                stack[sp] = far as u32;
                                sp += 1;
                            }
                            next = Some(near);
                        }
                        (Some(_), None) => next = Some(c0),
                        (None, Some(_)) => next = Some(c0 + 1),
                        (None, None) => {}
                    }
                }
            }
            node = match next {
                Some(n) => n,
                None if sp > 0 => {
                    sp -= 1;
                    stack[sp] as usize
                }
                None => break,
            };
        }
        (best.tri != u32::MAX).then_some(best)
    }
}

/// Per-ray constants of the box and triangle tests.
pub(crate) struct RayPre {
    org: Vec3,
    /// 1 / dir, with zero components replaced (their slab is handled apart, see `ray_box`).
    inv: Vec3,
    /// Direction component negative (slab planes swap).
    neg: [bool; 3],
    /// Direction component exactly zero.
    par: [bool; 3],
    any_par: bool,
    // Watertight triangle test (Woop, Benthin, Wald 2013): axis permutation and shear.
    kx: usize,
    ky: usize,
    kz: usize,
    sx: f32,
    sy: f32,
    sz: f32,
}

impl RayPre {
    pub(crate) fn new(org: Vec3, dir: Vec3) -> RayPre {
        let d = dir.to_array();
        let par = d.map(|c| c == 0.0);
        let inv = Vec3::from_array(d.map(|c| if c == 0.0 { 1.0 } else { 1.0 / c }));
        let neg = d.map(|c| c < 0.0);
        let a = dir.abs();
        // Largest component, lowest index on ties (bvh.glsl does the same).
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        // Keep the winding of the sheared triangle: swap when looking down -kz.
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        RayPre {
            org,
            inv,
            neg,
            par,
            any_par: par.iter().any(|&p| p),
            kx,
            ky,
            kz,
            sx: d[kx] / d[kz],
            sy: d[ky] / d[kz],
            sz: 1.0 / d[kz],
        }
    }
}

/// 1 + 2 gamma(3) (pbrt-v4): widening the exit distance by this keeps the box test conservative
/// under rounding, so a triangle on a box face is never culled by its box.
const BOX_FAR_SCALE: f32 = 1.0 + 2.0 * (3.0 * f32::EPSILON * 0.5) / (1.0 - 3.0 * f32::EPSILON * 0.5);

/// Slab test: entry distance of the ray into the box within [tmin, tmax], or None.
///
/// The near plane is chosen by the direction's sign rather than by min/max of the two plane
/// distances, so that an inverted box (the empty BVH) always misses. Axes where the direction is
/// exactly zero would give 0 * inf = NaN at a face: they are tested as "origin inside the slab
/// (faces included)" instead, which is exact. No NaN arises for finite origins and bounds.
#[inline]
fn ray_box(r: &RayPre, n: &BvhNode, tmin: f32, tmax: f32) -> Option<f32> {
    let mut t_near = tmin;
    let mut t_far = tmax;
    for a in 0..3 {
        let (lo, hi) = (n.bmin[a], n.bmax[a]);
        let (tn, tf) = if r.any_par && r.par[a] {
            let o = r.org[a];
            if o >= lo && o <= hi {
                (-f32::MAX, f32::MAX)
            } else {
                (f32::MAX, -f32::MAX)
            }
        } else {
            let t0 = (lo - r.org[a]) * r.inv[a];
            let t1 = (hi - r.org[a]) * r.inv[a];
            if r.neg[a] {
                (t1, t0)
            } else {
                (t0, t1)
            }
        };
        // Written as comparisons so that a NaN (non-finite input) leaves the interval unchanged
        // rather than poisoning it; the GLSL uses max/min, whose NaN behaviour differs, but
        // only for non-finite input.
        if tn > t_near {
            t_near = tn;
        }
        let tf = tf * BOX_FAR_SCALE;
        if tf < t_far {
            t_far = tf;
        }
    }
    (t_near <= t_far).then_some(t_near)
}

/// Watertight ray/triangle test (Woop, Benthin, Wald 2013, without the double-precision
/// fallback): hit distance and barycentrics (u for p1, v for p2) when tmin < t < tmax.
///
/// Edges shared by two triangles compute edge functions that are exact negatives of each other
/// (same products, swapped subtraction), so a ray through a shared edge hits at least one of
/// them. Points exactly on an edge count as inside. The GLSL marks these products `precise`
/// so that no fused multiply-add breaks that symmetry.
#[inline]
fn ray_triangle(r: &RayPre, tri: &[Vec3; 3], tmin: f32, tmax: f32) -> Option<(f32, f32, f32)> {
    let a = tri[0] - r.org;
    let b = tri[1] - r.org;
    let c = tri[2] - r.org;
    let (kx, ky, kz) = (r.kx, r.ky, r.kz);
    let ax = a[kx] - r.sx * a[kz];
    let ay = a[ky] - r.sy * a[kz];
    let bx = b[kx] - r.sx * b[kz];
    let by = b[ky] - r.sy * b[kz];
    let cx = c[kx] - r.sx * c[kz];
    let cy = c[ky] - r.sy * c[kz];
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + v + w;
    // Zero: the ray lies in the triangle's plane, or the triangle is degenerate. NaN: non-finite
    // input; `!(det != 0)` rejects both.
    if !(det != 0.0) {
        return None;
    }
    let az = r.sz * a[kz];
    let bz = r.sz * b[kz];
    let cz = r.sz * c[kz];
    let t_scaled = u * az + v * bz + w * cz;
    let inv_det = 1.0 / det;
    let t = t_scaled * inv_det;
    if !(t > tmin && t < tmax) {
        return None;
    }
    Some((t, v * inv_det, w * inv_det))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// Small deterministic generator (xorshift64*), so the tests need no crate.
    struct Rng(u64);
    impl Rng {
        fn next_u32(&mut self) -> u32 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 32) as u32
        }
        fn f(&mut self) -> f32 {
            (self.next_u32() >> 8) as f32 / (1u32 << 24) as f32
        }
        fn range(&mut self, lo: f32, hi: f32) -> f32 {
            lo + (hi - lo) * self.f()
        }
        fn vec(&mut self, lo: f32, hi: f32) -> Vec3 {
            Vec3::new(self.range(lo, hi), self.range(lo, hi), self.range(lo, hi))
        }
        fn unit(&mut self) -> Vec3 {
            loop {
                let v = self.vec(-1.0, 1.0);
                let l = v.length_squared();
                if l > 1e-4 && l <= 1.0 {
                    return v / l.sqrt();
                }
            }
        }
    }

    fn brute(geom: &[[Vec3; 3]], o: Vec3, d: Vec3, tmin: f32, tmax: f32) -> Option<Hit> {
        let r = RayPre::new(o, d);
        let mut best: Option<Hit> = None;
        for (i, t) in geom.iter().enumerate() {
            let lim = best.map_or(tmax, |h| h.t);
            if let Some((t, u, v)) = ray_triangle(&r, t, tmin, lim) {
                best = Some(Hit { t, tri: i as u32, u, v });
            }
        }
        best
    }

    /// Full structural check of the invariants in the module doc.
    fn check_structure(bvh: &Bvh, tris: &[[Vec3; 3]]) {
        assert!(!bvh.nodes.is_empty());
        assert_eq!(bvh.order.len(), tris.len());
        let mut seen = vec![false; tris.len()];
        for &i in &bvh.order {
            assert!(!seen[i as usize], "triangle {i} twice in order");
            seen[i as usize] = true;
        }
        if tris.is_empty() {
            return;
        }
        let geom = bvh.ordered_geometry(tris);
        let mut covered = vec![0u32; tris.len()];
        let mut reached = vec![false; bvh.nodes.len()];
        let mut stack = vec![(0usize, 0u32)];
        let inside = |n: &BvhNode, p: Vec3| {
            (0..3).all(|a| p[a] >= n.bmin[a] && p[a] <= n.bmax[a])
        };
        while let Some((i, d)) = stack.pop() {
            assert!(!reached[i], "node {i} reached twice");
            reached[i] = true;
            assert!(d <= MAX_DEPTH, "leaf deeper than MAX_DEPTH");
            let n = bvh.nodes[i];
            if n.count > 0 {
                assert!(n.count <= MAX_LEAF, "leaf of {}", n.count);
                for t in n.first..n.first + n.count {
                    covered[t as usize] += 1;
                    for p in geom[t as usize] {
                        assert!(inside(&n, p), "leaf {i} does not contain its triangle {t}");
                    }
                }
            } else {
                let c = n.first as usize;
                assert!(c > i && c + 1 < bvh.nodes.len(), "children of {i} at {c}");
                for k in [c, c + 1] {
                    let ch = bvh.nodes[k];
                    for a in 0..3 {
                        assert!(ch.bmin[a] >= n.bmin[a] && ch.bmax[a] <= n.bmax[a], "child {k} outside {i}");
                    }
                    stack.push((k, d + 1));
                }
            }
        }
        assert!(reached.iter().all(|&r| r), "unreachable nodes");
        assert!(covered.iter().all(|&c| c == 1), "a BVH position is not in exactly one leaf");
    }

    fn compare_with_brute(tris: &[[Vec3; 3]], rays: &[(Vec3, Vec3)], tmin: f32) -> usize {
        let bvh = Bvh::build(tris);
        check_structure(&bvh, tris);
        let geom = bvh.ordered_geometry(tris);
        let mut hits = 0;
        for &(o, d) in rays {
            let a = bvh.intersect(&geom, o, d, tmin, f32::INFINITY);
            let b = brute(&geom, o, d, tmin, f32::INFINITY);
            match (a, b) {
                (None, None) => {}
                (Some(a), Some(b)) => {
                    hits += 1;
                    assert!((a.t - b.t).abs() <= 1e-5 * b.t.abs(), "t {} vs brute {}", a.t, b.t);
                    if a.tri != b.tri {
                        // A tie: the brute-force triangle is hit at the same distance too.
                        let r = RayPre::new(o, d);
                        let t2 = ray_triangle(&r, &geom[a.tri as usize], tmin, f32::INFINITY).unwrap().0;
                        assert!((t2 - b.t).abs() <= 1e-5 * b.t.abs(), "different triangle, not a tie");
                    }
                    assert!(bvh.any_hit(&geom, o, d, tmin, f32::INFINITY));
                    assert!(!bvh.any_hit(&geom, o, d, tmin, b.t * (1.0 - 1e-5)), "any_hit before the closest hit");
                }
                (a, b) => panic!("bvh {a:?} vs brute {b:?} for ray {o} {d}"),
            }
        }
        hits
    }

    #[test]
    fn bvh_node_layout_matches_glsl() {
        assert_eq!(size_of::<BvhNode>(), 32);
        assert_eq!(offset_of!(BvhNode, bmin), 0);
        assert_eq!(offset_of!(BvhNode, first), 12);
        assert_eq!(offset_of!(BvhNode, bmax), 16);
        assert_eq!(offset_of!(BvhNode, count), 28);
    }

    #[test]
    fn glsl_constants_match() {
        let src = include_str!("../../glsl/common/bvh.glsl");
        assert!(src.contains(&format!("#define BVH_STACK_SIZE {MAX_DEPTH}")));
        assert!(src.contains(&format!("#define BVH_MAX_LEAF {MAX_LEAF}u")));
        let scale = src.split("#define BVH_BOX_FAR_SCALE ").nth(1).unwrap().split_whitespace().next().unwrap();
        assert_eq!(scale.parse::<f32>().unwrap(), BOX_FAR_SCALE);
    }

    #[test]
    fn random_soup_matches_brute_force() {
        let mut rng = Rng(0x1234_5678_9abc_def1);
        let tris: Vec<[Vec3; 3]> = (0..3000)
            .map(|_| {
                let c = rng.vec(-10.0, 10.0);
                let s = rng.range(0.05, 1.5);
                [c + rng.vec(-s, s), c + rng.vec(-s, s), c + rng.vec(-s, s)]
            })
            .collect();
        let mut rays = Vec::new();
        for _ in 0..4000 {
            // From outside, aimed at a point inside, and from inside in any direction.
            let o = rng.unit() * 20.0;
            rays.push((o, rng.vec(-8.0, 8.0) - o));
            rays.push((rng.vec(-10.0, 10.0), rng.unit()));
        }
        // Axis-parallel directions (zero components, the slab special case).
        for _ in 0..500 {
            let o = rng.vec(-12.0, 12.0);
            let axis = (rng.next_u32() % 3) as usize;
            let mut d = Vec3::ZERO;
            d[axis] = if rng.f() < 0.5 { -1.0 } else { 1.0 };
            rays.push((o, d));
        }
        let hits = compare_with_brute(&tris, &rays, 1e-4);
        assert!(hits > 2000, "too few hits to be a test: {hits}");
    }

    fn sphere(n_lat: usize, n_lon: usize, c: Vec3, r: f32) -> Vec<[Vec3; 3]> {
        let p = |i: usize, j: usize| {
            let th = std::f32::consts::PI * i as f32 / n_lat as f32;
            let ph = 2.0 * std::f32::consts::PI * (j % n_lon) as f32 / n_lon as f32;
            c + r * Vec3::new(th.sin() * ph.cos(), th.cos(), th.sin() * ph.sin())
        };
        let mut tris = Vec::new();
        for i in 0..n_lat {
            for j in 0..n_lon {
                // Poles give zero-area triangles: kept, on purpose.
                tris.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
                tris.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
            }
        }
        tris
    }

    #[test]
    fn tessellated_sphere_matches_brute_force_and_is_closed() {
        let c = Vec3::new(0.5, -0.25, 1.0);
        let tris = sphere(48, 96, c, 2.0);
        let mut rng = Rng(42);
        let mut rays = Vec::new();
        for _ in 0..4000 {
            let o = c + rng.unit() * 6.0;
            rays.push((o, c + rng.vec(-1.9, 1.9) - o));
        }
        let mut inner = Vec::new();
        for _ in 0..2000 {
            inner.push((c + rng.vec(-0.5, 0.5), rng.unit()));
        }
        compare_with_brute(&tris, &rays, 1e-4);
        compare_with_brute(&tris, &inner, 1e-4);
        // From inside a closed mesh every ray must hit: a miss is a crack.
        let bvh = Bvh::build(&tris);
        let geom = bvh.ordered_geometry(&tris);
        for &(o, d) in &inner {
            let h = bvh.intersect(&geom, o, d, 0.0, f32::INFINITY).expect("ray escaped a closed sphere");
            let p = o + d * h.t;
            assert!(((p - c).length() - 2.0).abs() < 0.01);
        }
    }

    #[test]
    fn shared_edge_is_watertight() {
        // Two triangles sharing the edge p1-p2 (a fold, not coplanar); rays aimed at points of
        // the shared edge (up to rounding of the aim point) from where the two triangles lie on
        // either side of the edge must hit one of them. (Where both project to the same side,
        // the edge is a silhouette and a miss is correct.)
        let p0 = Vec3::new(-1.0, -0.3, 0.2);
        let p1 = Vec3::new(0.1, -1.0, -0.1);
        let p2 = Vec3::new(0.2, 1.1, 0.3);
        let p3 = Vec3::new(1.3, 0.2, -0.4);
        let tris = vec![[p0, p1, p2], [p2, p1, p3]];
        let bvh = Bvh::build(&tris);
        let geom = bvh.ordered_geometry(&tris);
        let mut rng = Rng(7);
        let mut tested = 0;
        for k in 0..20000 {
            let s = rng.range(0.01, 0.99);
            let target = p1 + (p2 - p1) * s;
            let o = if k % 2 == 0 { Vec3::new(0.1, 0.05, 5.0) + rng.vec(-3.0, 3.0) } else { rng.unit() * 4.0 };
            let d = (target - o).normalize();
            let e = p2 - p1;
            let side0 = d.dot(e.cross(p0 - p1));
            let side3 = d.dot(e.cross(p3 - p1));
            // Opposite sides with a margin, and not grazing either triangle.
            let n0 = (p1 - p0).cross(p2 - p0).normalize();
            let n1 = (p1 - p2).cross(p3 - p2).normalize();
            if side0 * side3 > -1e-2 || d.dot(n0).abs() < 0.05 || d.dot(n1).abs() < 0.05 {
                continue;
            }
            tested += 1;
            assert!(bvh.intersect(&geom, o, target - o, 0.0, f32::INFINITY).is_some(), "ray through the shared edge missed ({k})");
        }
        assert!(tested > 5000, "{tested}");
        // Axis-aligned ray exactly through the shared edge of two triangles in z = 0 (x = 0 edge):
        // both the box faces and the edge functions are hit exactly.
        let q = vec![
            [Vec3::new(-1.0, -1.0, 0.0), Vec3::new(0.0, -1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)],
            [Vec3::new(0.0, -1.0, 0.0), Vec3::new(1.0, -1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)],
        ];
        let bvh = Bvh::build(&q);
        let geom = bvh.ordered_geometry(&q);
        for y in [-0.5f32, 0.0, 0.25, 0.9] {
            for dz in [-1.0f32, 1.0] {
                let o = Vec3::new(0.0, y, -dz * 3.0);
                let h = bvh.intersect(&geom, o, Vec3::new(0.0, 0.0, dz), 0.0, f32::INFINITY);
                assert!(h.is_some_and(|h| (h.t - 3.0).abs() < 1e-6), "axis ray at y={y} dz={dz}: {h:?}");
            }
        }
    }

    #[test]
    fn empty_scene_never_hits() {
        let bvh = Bvh::build(&[]);
        assert_eq!(bvh.nodes.len(), 1);
        assert!(bvh.order.is_empty());
        check_structure(&bvh, &[]);
        // The inverted root misses even when traversal is forced on it (as the GPU would).
        let r = RayPre::new(Vec3::ZERO, Vec3::new(0.3, -0.2, 1.0));
        assert!(ray_box(&r, &bvh.nodes[0], 0.0, f32::INFINITY).is_none());
        let r = RayPre::new(Vec3::ZERO, Vec3::new(-1.0, 0.0, 0.0));
        assert!(ray_box(&r, &bvh.nodes[0], 0.0, f32::INFINITY).is_none());
        assert!(bvh.intersect(&[], Vec3::ZERO, Vec3::Z, 0.0, f32::INFINITY).is_none());
        assert_eq!(bvh.depth(), 0);
    }

    #[test]
    fn single_triangle() {
        let tris = [[Vec3::new(-1.0, -1.0, -2.0), Vec3::new(1.0, -1.0, -2.0), Vec3::new(0.0, 1.0, -2.0)]];
        let bvh = Bvh::build(&tris);
        check_structure(&bvh, &tris);
        assert_eq!(bvh.nodes.len(), 1);
        assert_eq!((bvh.nodes[0].first, bvh.nodes[0].count), (0, 1));
        let geom = bvh.ordered_geometry(&tris);
        let h = bvh.intersect(&geom, Vec3::ZERO, -Vec3::Z, 0.0, f32::INFINITY).unwrap();
        assert_eq!(h.tri, 0);
        assert!((h.t - 2.0).abs() < 1e-6);
        // The barycentrics reproduce the hit point.
        let p = geom[0][0] * (1.0 - h.u - h.v) + geom[0][1] * h.u + geom[0][2] * h.v;
        assert!((p - Vec3::new(0.0, 0.0, -2.0)).length() < 1e-6);
        assert!(bvh.intersect(&geom, Vec3::ZERO, Vec3::Z, 0.0, f32::INFINITY).is_none());
        assert!(bvh.intersect(&geom, Vec3::ZERO, -Vec3::Z, 0.0, 1.5).is_none());
        assert!(bvh.intersect(&geom, Vec3::new(5.0, 0.0, 0.0), -Vec3::Z, 0.0, f32::INFINITY).is_none());
    }

    #[test]
    fn degenerate_input_builds_and_traverses() {
        // All identical centroids (median fallback), zero-area triangles, points, and a
        // non-finite vertex: the build terminates within its depth and leaf bounds.
        let p = Vec3::new(1.0, 2.0, 3.0);
        let mut tris: Vec<[Vec3; 3]> = (0..1000).map(|_| [p, p, p]).collect();
        check_structure(&Bvh::build(&tris), &tris);
        let mut rng = Rng(3);
        for t in tris.iter_mut() {
            let a = rng.vec(-1.0, 1.0);
            *t = [p - a, p, p + a]; // zero area, same centroid
        }
        check_structure(&Bvh::build(&tris), &tris);
        tris.push([Vec3::new(f32::NAN, 0.0, 0.0), Vec3::ZERO, Vec3::ONE]);
        tris.push([Vec3::splat(f32::INFINITY), Vec3::ZERO, Vec3::X]);
        tris.push([Vec3::new(-1.0, -1.0, 3.0), Vec3::new(1.0, -1.0, 3.0), Vec3::new(0.0, 5.0, 3.0)]);
        let bvh = Bvh::build(&tris);
        assert_eq!(bvh.order.len(), tris.len());
        let geom = bvh.ordered_geometry(&tris);
        let h = bvh.intersect(&geom, Vec3::new(0.0, 0.0, -1.0), Vec3::Z, 0.0, f32::INFINITY).unwrap();
        assert_eq!(bvh.order[h.tri as usize] as usize, tris.len() - 1);
        // Many coincident triangles on a plane: identical centroids with real area.
        let quad = [Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, -1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)];
        let stack: Vec<_> = (0..500).map(|_| quad).collect();
        let bvh = Bvh::build(&stack);
        check_structure(&bvh, &stack);
        let geom = bvh.ordered_geometry(&stack);
        assert!(bvh.intersect(&geom, Vec3::new(0.0, 0.0, 1.0), -Vec3::Z, 0.0, f32::INFINITY).is_some());
    }

    #[test]
    fn depth_stays_bounded_on_adversarial_input() {
        // Exponentially spaced triangles make SAH peel one triangle per level; the depth budget
        // must switch to median splits before MAX_DEPTH.
        let tris: Vec<[Vec3; 3]> = (0..2000)
            .map(|i| {
                let x = 1.1f32.powi(i % 400) + i as f32 * 1e-3;
                [Vec3::new(x, 0.0, 0.0), Vec3::new(x, 1e-3, 0.0), Vec3::new(x, 0.0, 1e-3)]
            })
            .collect();
        let bvh = Bvh::build(&tris);
        check_structure(&bvh, &tris);
        assert!(bvh.depth() <= MAX_DEPTH);
    }

    #[test]
    fn large_build_is_parallel_and_consistent() {
        // Big enough to hand a subtree to the second thread (PARALLEL_THRESHOLD).
        let mut rng = Rng(99);
        let tris: Vec<[Vec3; 3]> = (0..200_000)
            .map(|_| {
                let c = rng.vec(-100.0, 100.0);
                [c, c + rng.vec(-0.5, 0.5), c + rng.vec(-0.5, 0.5)]
            })
            .collect();
        let bvh = Bvh::build(&tris);
        check_structure(&bvh, &tris);
        let mut rays = Vec::new();
        for _ in 0..300 {
            rays.push((rng.unit() * 150.0, rng.vec(-90.0, 90.0)));
        }
        for r in rays.iter_mut() {
            r.1 -= r.0;
        }
        compare_with_brute(&tris, &rays, 0.0);
    }

    /// `cargo test --release -p dofray-engine --lib bvh -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn build_1m_triangles_timing() {
        let mut rng = Rng(5);
        let tris: Vec<[Vec3; 3]> = (0..1_000_000)
            .map(|_| {
                let c = rng.vec(-100.0, 100.0);
                [c, c + rng.vec(-0.3, 0.3), c + rng.vec(-0.3, 0.3)]
            })
            .collect();
        let t0 = std::time::Instant::now();
        let bvh = Bvh::build(&tris);
        let dt = t0.elapsed();
        let sphere = sphere(500, 1000, Vec3::ZERO, 10.0);
        let t1 = std::time::Instant::now();
        let sb = Bvh::build(&sphere);
        let dt2 = t1.elapsed();
        let geom = bvh.ordered_geometry(&tris);
        let t2 = std::time::Instant::now();
        let mut hits = 0;
        for _ in 0..100_000 {
            let o = rng.unit() * 150.0;
            hits += bvh.intersect(&geom, o, rng.vec(-90.0, 90.0) - o, 0.0, f32::INFINITY).is_some() as u32;
        }
        let dt3 = t2.elapsed();
        let sgeom = sb.ordered_geometry(&sphere);
        let t3 = std::time::Instant::now();
        let mut shits = 0;
        for _ in 0..100_000 {
            let o = rng.unit() * 30.0;
            shits += sb.intersect(&sgeom, o, rng.vec(-10.0, 10.0) - o, 0.0, f32::INFINITY).is_some() as u32;
        }
        println!("sphere: 100k rays {:?} ({shits} hits)", t3.elapsed());
        println!(
            "1M soup: {:?}, {} nodes, depth {}; 1M sphere: {:?}, {} nodes, depth {}; 100k rays {:?} ({hits} hits)",
            dt,
            bvh.nodes.len(),
            bvh.depth(),
            dt2,
            sb.nodes.len(),
            sb.depth(),
            dt3
        );
        check_structure(&bvh, &tris);
    }
}
