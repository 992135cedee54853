//! Shadow rays on an eight-wide BVH: obvhs's binary BVH ([`BUILD`]: PLOC, reinsertion,
//! leaves of up to 8 triangles) collapsed to nodes of eight children whose boxes are tested
//! together, each leaf one packet of eight triangles tested together (Möller-Trumbore
//! without a division, as Embree does: the barycentrics and the distance are compared
//! scaled by the determinant), stopping at the first hit. Where the CPU has AVX2 and
//! FMA (chosen at construction) the loop is written in its intrinsics: one compare
//! gives the mask of boxes the ray enters, and the leaves among them are tested before
//! the inner nodes are pushed. Elsewhere plain Rust on fixed-size arrays, which the
//! compiler vectorizes as SSE. Children are not sorted by distance: the nearest box
//! holds the surface the ray leaves, which rarely blocks it (the widths and orders
//! tried against Embree: docs/results/trainer.md, "Shadow-ray throughput", `benches/rays.rs`).

use glam::{Vec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::bvh2::Bvh2;
use obvhs::bvh2::node::Bvh2Node;
use obvhs::triangle::Triangle;

/// How the binary BVH is built: obvhs's slowest preset (triangles split before the
/// build, every node tried for reinsertion), leaves of at most 8 triangles (one
/// packet each), and leaves collapsed as if a node cost 8 triangle tests, not 3: a
/// packet tests 8 at once. 9% fewer nodes and 10% fewer packets per shadow ray than
/// the medium preset on the dragon, for 0.5 s of build instead of 0.1 s.
pub(super) const BUILD: BvhBuildParams =
    BvhBuildParams { max_prims_per_leaf: 8, collapse_traversal_cost: 8.0, ..BvhBuildParams::very_slow_build() };

/// Child slot value of nothing. An empty slot's box is inverted (low +inf, high -inf),
/// which no ray enters.
const EMPTY: u32 = u32::MAX;
/// Bits of a leaf's first packet index; the 3 bits above hold its packet count - 1.
const PACKET_BITS: u32 = 28;

/// Children per node: one AVX register of box bounds per axis and side.
const WIDTH: usize = 8;
/// Nodes to visit kept inline during a traversal (more spill to the heap).
const STACK: usize = 64;
/// Triangles per packet.
const LANES: usize = 8;

/// `WIDTH` children: their boxes per axis (`bounds[2 * axis]` lows, `[2 * axis + 1]`
/// highs) and what each is. Four cache lines.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Node {
    bounds: [[f32; WIDTH]; 6],
    child: [u32; WIDTH],
    /// Bit `i` is set when child `i` is a leaf, so a mask of entered boxes splits in two.
    leaves: u32,
}

const EMPTY_NODE: Node = Node {
    bounds: [
        [f32::INFINITY; WIDTH],
        [f32::NEG_INFINITY; WIDTH],
        [f32::INFINITY; WIDTH],
        [f32::NEG_INFINITY; WIDTH],
        [f32::INFINITY; WIDTH],
        [f32::NEG_INFINITY; WIDTH],
    ],
    child: [EMPTY; WIDTH],
    leaves: 0,
};

/// Up to eight triangles, structure of arrays: a vertex, the two edges from it and
/// their cross product (`e1 x e2`, unnormalized). Unused lanes hold degenerate
/// triangles (all zero), which nothing hits.
#[derive(Clone, Copy, Default)]
#[repr(C, align(32))]
struct Packet {
    v0: [[f32; LANES]; 3],
    e1: [[f32; LANES]; 3],
    e2: [[f32; LANES]; 3],
    normal: [[f32; LANES]; 3],
}

/// The occlusion BVH of a triangle scene.
pub(super) struct WideBvh {
    nodes: Vec<Node>,
    packets: Vec<Packet>,
    /// The CPU has AVX2 and FMA.
    fma: bool,
}

impl WideBvh {
    /// Collapses `bvh` (over `triangles`, leaf slots mapped by its
    /// `primitive_indices`) into eight-wide nodes.
    pub(super) fn new(bvh: &Bvh2, triangles: &[Triangle]) -> Self {
        #[cfg(target_arch = "x86_64")]
        let fma = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
        #[cfg(not(target_arch = "x86_64"))]
        let fma = false;
        let mut out = Self { nodes: Vec::new(), packets: Vec::new(), fma };
        if bvh.nodes.is_empty() || triangles.is_empty() {
            out.nodes.push(EMPTY_NODE);
            return out;
        }
        let root = &bvh.nodes[0];
        if root.prim_count > 0 {
            // A single leaf: one node with one child.
            let code = out.leaf(bvh, root, triangles);
            let mut node = EMPTY_NODE;
            set_bounds(&mut node, 0, root);
            node.child[0] = code;
            node.leaves = 1;
            out.nodes.push(node);
        } else {
            out.inner(bvh, 0, triangles);
        }
        out
    }

    /// Appends the eight-wide node for inner node `index` of `bvh` (and below it);
    /// returns its index.
    fn inner(&mut self, bvh: &Bvh2, index: usize, triangles: &[Triangle]) -> u32 {
        let first = bvh.nodes[index].first_index as usize;
        let mut children = vec![first, first + 1];
        // Open the largest inner child until there are WIDTH.
        while children.len() < WIDTH {
            let best = children
                .iter()
                .enumerate()
                .filter(|(_, c)| bvh.nodes[**c].prim_count == 0)
                .max_by(|a, b| bvh.nodes[*a.1].aabb.half_area().total_cmp(&bvh.nodes[*b.1].aabb.half_area()));
            let Some((slot, &c)) = best else { break };
            let f = bvh.nodes[c].first_index as usize;
            children[slot] = f;
            children.push(f + 1);
        }
        let at = self.nodes.len();
        self.nodes.push(EMPTY_NODE);
        for (slot, &c) in children.iter().enumerate() {
            let node = &bvh.nodes[c];
            let code =
                if node.prim_count > 0 { self.leaf(bvh, node, triangles) } else { self.inner(bvh, c, triangles) };
            set_bounds(&mut self.nodes[at], slot, node);
            self.nodes[at].child[slot] = code;
            self.nodes[at].leaves |= u32::from(node.prim_count > 0) << slot;
        }
        at as u32
    }

    /// Packs a leaf's triangles; returns its child code.
    fn leaf(&mut self, bvh: &Bvh2, node: &Bvh2Node, triangles: &[Triangle]) -> u32 {
        let first = self.packets.len() as u32;
        let slots = node.first_index as usize..(node.first_index + node.prim_count) as usize;
        let ids: Vec<usize> = bvh.primitive_indices[slots].iter().map(|&i| i as usize).collect();
        for group in ids.chunks(LANES) {
            let mut p = Packet::default();
            for (lane, &id) in group.iter().enumerate() {
                let t = &triangles[id];
                let (e1, e2) = (t.v1 - t.v0, t.v2 - t.v0);
                let normal = e1.cross(e2);
                for axis in 0..3 {
                    p.v0[axis][lane] = t.v0[axis];
                    p.e1[axis][lane] = e1[axis];
                    p.e2[axis][lane] = e2[axis];
                    p.normal[axis][lane] = normal[axis];
                }
            }
            self.packets.push(p);
        }
        let count = self.packets.len() as u32 - first;
        // More than 8 packets per leaf or 2^28 packets: the builder would need smaller leaves.
        assert!(count <= 8 && first < 1 << PACKET_BITS, "leaf too large for the wide BVH");
        ((count - 1) << PACKET_BITS) | first
    }

    /// Whether the ray from `origin` along `direction` (no zero component) meets
    /// nothing at a distance above 0.
    #[inline]
    pub(super) fn unoccluded(&self, origin: Vec3A, direction: Vec3) -> bool {
        #[cfg(target_arch = "x86_64")]
        if self.fma {
            #[allow(unsafe_code)]
            // SAFETY: `fma` is set only when the CPU has AVX2 and FMA.
            return unsafe { self.traverse_avx2::<STACK>(origin, direction) };
        }
        self.traverse::<STACK>(origin, direction)
    }

    /// [`WideBvh::traverse`], never inlined: the fallback of the AVX2 loop.
    #[cfg(target_arch = "x86_64")]
    #[inline(never)]
    fn traverse_portable(&self, origin: Vec3A, direction: Vec3) -> bool {
        self.traverse::<STACK>(origin, direction)
    }

    /// The portable loop: per child, a slab test and a branch.
    #[inline(always)]
    fn traverse<const INLINE: usize>(&self, origin: Vec3A, direction: Vec3) -> bool {
        let (o, d) = (origin.to_array(), direction.to_array());
        let slabs = Slabs::new(o, d);
        let mut to_visit = ToVisit::<INLINE>::root();
        while let Some(index) = to_visit.pop() {
            let node = &self.nodes[index as usize];
            let mut t_near = [0.0f32; WIDTH];
            let mut t_far = [f32::INFINITY; WIDTH];
            for a in 0..3 {
                let (lo, hi) = (&node.bounds[slabs.near[a]], &node.bounds[slabs.near[a] ^ 1]);
                for i in 0..WIDTH {
                    // Plain comparisons: no NaN here, so no NaN handling either.
                    let (enter, exit) = (lo[i] * slabs.inv[a] - slabs.o_inv[a], hi[i] * slabs.inv[a] - slabs.o_inv[a]);
                    t_near[i] = if enter > t_near[i] { enter } else { t_near[i] };
                    t_far[i] = if exit < t_far[i] { exit } else { t_far[i] };
                }
            }
            for i in 0..WIDTH {
                if t_near[i] > t_far[i] {
                    continue;
                }
                if node.leaves & (1 << i) == 0 {
                    to_visit.push(node.child[i]);
                } else if self.leaf_packets(node.child[i]).iter().any(|p| p.hit(&o, &d)) {
                    return false;
                }
            }
        }
        true
    }

    /// The same traversal in AVX2 + FMA intrinsics: the eight slab tests fused, one
    /// mask of the boxes entered, their leaves tested before their inner nodes are
    /// pushed (a leaf may end the ray at once). Its stack of nodes to visit is an
    /// array alone: a ray that would overflow it starts again on the portable loop,
    /// which spills. (A `Vec` for spilling here, even unused, costs 10%.)
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn traverse_avx2<const INLINE: usize>(&self, origin: Vec3A, direction: Vec3) -> bool {
        use std::arch::x86_64::*;
        let (o, d) = (origin.to_array(), direction.to_array());
        let slabs = Slabs::new(o, d);
        let inv = [_mm256_set1_ps(slabs.inv[0]), _mm256_set1_ps(slabs.inv[1]), _mm256_set1_ps(slabs.inv[2])];
        let o_inv = [_mm256_set1_ps(slabs.o_inv[0]), _mm256_set1_ps(slabs.o_inv[1]), _mm256_set1_ps(slabs.o_inv[2])];
        let (near, far) = (slabs.near, [slabs.near[0] ^ 1, slabs.near[1] ^ 1, slabs.near[2] ^ 1]);
        let mut stack = [0u32; INLINE];
        let mut depth = 1;
        while depth > 0 {
            depth -= 1;
            let node = &self.nodes[stack[depth] as usize];
            let [nx, ny, nz] = slab_distances(&node.bounds, near, inv, o_inv);
            let [fx, fy, fz] = slab_distances(&node.bounds, far, inv, o_inv);
            let t_near = _mm256_max_ps(_mm256_max_ps(nx, ny), _mm256_max_ps(nz, _mm256_setzero_ps()));
            let t_far = _mm256_min_ps(_mm256_min_ps(fx, fy), _mm256_min_ps(fz, _mm256_set1_ps(f32::INFINITY)));
            let entered = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(t_near, t_far)) as u32;
            for i in Bits(entered & node.leaves) {
                for packet in self.leaf_packets(node.child[i]) {
                    if packet.hit_avx2(&o, &d) {
                        return false;
                    }
                }
            }
            for i in Bits(entered & !node.leaves) {
                if depth == INLINE {
                    return self.traverse_portable(origin, direction);
                }
                stack[depth] = node.child[i];
                depth += 1;
            }
        }
        true
    }

    /// The packets of the leaf with child code `child`.
    #[inline(always)]
    fn leaf_packets(&self, child: u32) -> &[Packet] {
        let first = (child & ((1 << PACKET_BITS) - 1)) as usize;
        let count = ((child >> PACKET_BITS) & 7) as usize + 1;
        &self.packets[first..first + count]
    }
}

/// A ray set up for slab tests: per axis its inverse direction, `origin / direction`,
/// and which bound it meets first (`bounds[near]`, the other is `near ^ 1`).
struct Slabs {
    inv: [f32; 3],
    o_inv: [f32; 3],
    near: [usize; 3],
}

impl Slabs {
    #[inline(always)]
    fn new(o: [f32; 3], d: [f32; 3]) -> Self {
        let inv = d.map(|x| 1.0 / x);
        Self {
            inv,
            o_inv: std::array::from_fn(|a| o[a] * inv[a]),
            near: std::array::from_fn(|a| 2 * a + usize::from(inv[a] < 0.0)),
        }
    }
}

/// Nodes still to visit: `INLINE` of them in an array; past that (a tree deeper than
/// any the builder makes for real meshes: each level adds at most 7) they spill to a
/// Vec, so no node is ever dropped. Starts with the root, node 0.
struct ToVisit<const INLINE: usize> {
    inline: [u32; INLINE],
    depth: usize,
    spilled: Vec<u32>, // allocates only when used
}

impl<const INLINE: usize> ToVisit<INLINE> {
    #[inline(always)]
    fn root() -> Self {
        Self { inline: [0; INLINE], depth: 1, spilled: Vec::new() }
    }

    #[inline(always)]
    fn push(&mut self, node: u32) {
        if self.depth < INLINE {
            self.inline[self.depth] = node;
            self.depth += 1;
        } else {
            self.spilled.push(node);
        }
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<u32> {
        if let Some(node) = self.spilled.pop() {
            return Some(node);
        }
        self.depth = self.depth.checked_sub(1)?;
        Some(self.inline[self.depth])
    }
}

/// The indices of the set bits of a mask, lowest first.
struct Bits(u32);

impl Iterator for Bits {
    type Item = usize;

    #[inline(always)]
    fn next(&mut self) -> Option<usize> {
        if self.0 == 0 {
            return None;
        }
        let i = self.0.trailing_zeros() as usize;
        self.0 &= self.0 - 1;
        Some(i)
    }
}

fn set_bounds(node: &mut Node, slot: usize, child: &Bvh2Node) {
    for a in 0..3 {
        node.bounds[2 * a][slot] = child.aabb.min[a];
        node.bounds[2 * a + 1][slot] = child.aabb.max[a];
    }
}

impl Packet {
    /// Whether the ray meets any of the packet's triangles at a distance above 0.
    /// With `c = v0 - o`, `r = c x d` and `det = n . d`, the ray meets a triangle at
    /// barycentrics `(r . e2, -(r . e1)) / det` and distance `(n . c) / det`; all three
    /// are compared scaled by `|det|`, so there is no division.
    #[inline]
    fn hit(&self, o: &[f32; 3], d: &[f32; 3]) -> bool {
        let mut any = false;
        for i in 0..LANES {
            let lane = |rows: &[[f32; LANES]; 3]| [rows[0][i], rows[1][i], rows[2][i]];
            let (v0, e1, e2, n) = (lane(&self.v0), lane(&self.e1), lane(&self.e2), lane(&self.normal));
            let c = [v0[0] - o[0], v0[1] - o[1], v0[2] - o[2]];
            let r = cross(&c, d);
            let det = dot(&n, d);
            let sign = if det < 0.0 { -1.0 } else { 1.0 };
            let (u, v, t) = (dot(&r, &e2) * sign, -dot(&r, &e1) * sign, dot(&n, &c) * sign);
            any |= det != 0.0 && u >= 0.0 && v >= 0.0 && u + v <= det.abs() && t > 0.0;
        }
        any
    }

    /// [`Packet::hit`] in AVX2 + FMA intrinsics, the sign flips as XORs.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn hit_avx2(&self, o: &[f32; 3], d: &[f32; 3]) -> bool {
        use std::arch::x86_64::*;
        let d = [_mm256_set1_ps(d[0]), _mm256_set1_ps(d[1]), _mm256_set1_ps(d[2])];
        let v0 = rows(&self.v0);
        let c = [
            _mm256_sub_ps(v0[0], _mm256_set1_ps(o[0])),
            _mm256_sub_ps(v0[1], _mm256_set1_ps(o[1])),
            _mm256_sub_ps(v0[2], _mm256_set1_ps(o[2])),
        ];
        let r = [
            _mm256_fmsub_ps(c[1], d[2], _mm256_mul_ps(c[2], d[1])),
            _mm256_fmsub_ps(c[2], d[0], _mm256_mul_ps(c[0], d[2])),
            _mm256_fmsub_ps(c[0], d[1], _mm256_mul_ps(c[1], d[0])),
        ];
        let n = rows(&self.normal);
        let det = dot8(n, d);
        let negative_zero = _mm256_set1_ps(-0.0);
        let sign = _mm256_and_ps(det, negative_zero);
        let abs_det = _mm256_xor_ps(det, sign);
        let u = _mm256_xor_ps(dot8(r, rows(&self.e2)), sign);
        let v = _mm256_xor_ps(dot8(r, rows(&self.e1)), _mm256_xor_ps(sign, negative_zero));
        let t = _mm256_xor_ps(dot8(n, c), sign);
        let zero = _mm256_setzero_ps();
        let inside = _mm256_and_ps(
            _mm256_and_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(u, zero), _mm256_cmp_ps::<_CMP_GE_OQ>(v, zero)),
            _mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_add_ps(u, v), abs_det),
        );
        let ahead = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(t, zero), _mm256_cmp_ps::<_CMP_NEQ_OQ>(det, zero));
        _mm256_movemask_ps(_mm256_and_ps(inside, ahead)) != 0
    }
}

// The AVX2 helpers are `#[inline]` functions with the target feature, so that they
// inline into the AVX2 loop. (Closures were replaced on that reasoning too; measured,
// it made no difference beyond noise.)

/// Eight floats into a register.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn load(row: &[f32; 8]) -> std::arch::x86_64::__m256 {
    #[allow(unsafe_code)]
    // SAFETY: reads the 8 floats `row` holds; the CPU has AVX.
    unsafe {
        std::arch::x86_64::_mm256_loadu_ps(row.as_ptr())
    }
}

/// A packet's three rows of one quantity.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn rows(r: &[[f32; 8]; 3]) -> [std::arch::x86_64::__m256; 3] {
    [load(&r[0]), load(&r[1]), load(&r[2])]
}

/// Eight dot products of 3-vectors.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn dot8(a: [std::arch::x86_64::__m256; 3], b: [std::arch::x86_64::__m256; 3]) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    _mm256_fmadd_ps(a[0], b[0], _mm256_fmadd_ps(a[1], b[1], _mm256_mul_ps(a[2], b[2])))
}

/// Per box, the distance along the ray to the bound rows `side` (one per axis) on each
/// axis: where it enters (`side` = the near rows) or leaves each slab.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn slab_distances(
    bounds: &[[f32; 8]; 6],
    side: [usize; 3],
    inv: [std::arch::x86_64::__m256; 3],
    o_inv: [std::arch::x86_64::__m256; 3],
) -> [std::arch::x86_64::__m256; 3] {
    use std::arch::x86_64::*;
    [
        _mm256_fmsub_ps(load(&bounds[side[0]]), inv[0], o_inv[0]),
        _mm256_fmsub_ps(load(&bounds[side[1]]), inv[1], o_inv[1]),
        _mm256_fmsub_ps(load(&bounds[side[2]]), inv[2], o_inv[2]),
    ]
}

#[inline(always)]
fn cross(a: &[f32; 3], b: &[f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline(always)]
fn dot(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::rng::SplitMix;

    /// A random triangle soup: the BVH answers exactly as testing every triangle, on
    /// both code paths.
    #[test]
    fn agrees_with_testing_every_triangle() {
        let mut rng = SplitMix::new(11);
        let mut point = || Vec3A::new(rng.uniform(), rng.uniform(), rng.uniform());
        let triangles: Vec<Triangle> = (0..300)
            .map(|_| {
                let c = point() * 4.0;
                Triangle { v0: c + point() * 0.5, v1: c + point() * 0.5, v2: c + point() * 0.5 }
            })
            .collect();
        let bvh2 = obvhs::bvh2::builder::build_bvh2_from_tris(&triangles, BUILD, &mut std::time::Duration::default());
        let wide = WideBvh::new(&bvh2, &triangles);
        let (mut blocked, mut rng) = (0, SplitMix::new(12));
        for _ in 0..4000 {
            let origin = Vec3A::new(rng.uniform(), rng.uniform(), rng.uniform()) * 4.5;
            let direction = Vec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5).normalize();
            let mut one = Packet::default();
            let brute = triangles.iter().any(|t| {
                let (e1, e2) = (t.v1 - t.v0, t.v2 - t.v0);
                let normal = e1.cross(e2);
                for a in 0..3 {
                    (one.v0[a][0], one.e1[a][0], one.e2[a][0], one.normal[a][0]) = (t.v0[a], e1[a], e2[a], normal[a]);
                }
                one.hit(&origin.to_array(), &direction.to_array())
            });
            assert_eq!(wide.unoccluded(origin, direction), !brute, "ray from {origin} along {direction}");
            // The path of CPUs without AVX2 + FMA, whichever this one takes.
            assert_eq!(wide.traverse::<STACK>(origin, direction), !brute, "portable path, ray from {origin}");
            // A stack of one: every other node to visit spills, none is lost.
            assert_eq!(wide.traverse::<1>(origin, direction), !brute, "spilling, ray from {origin}");
            #[cfg(target_arch = "x86_64")]
            if wide.fma {
                #[allow(unsafe_code)]
                // SAFETY: the CPU has AVX2 and FMA.
                let spilled = unsafe { wide.traverse_avx2::<1>(origin, direction) };
                assert_eq!(spilled, !brute, "spilling on the AVX2 path, ray from {origin}");
            }
            blocked += usize::from(brute);
        }
        assert!((200..3800).contains(&blocked), "the test needs both outcomes: {blocked} of 4000 blocked");
    }

    #[test]
    fn an_empty_scene_blocks_nothing() {
        let wide = WideBvh::new(&Bvh2::default(), &[]);
        assert!(wide.unoccluded(Vec3A::ZERO, Vec3::new(0.3, 0.4, 0.5).normalize()));
    }
}
