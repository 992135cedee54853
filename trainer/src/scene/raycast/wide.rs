//! Shadow rays on an eight-wide BVH: obvhs's binary BVH (PLOC, reinsertion, leaves
//! of up to 8 triangles) collapsed to nodes of eight children whose boxes are tested
//! together, each leaf one packet of eight triangles tested together
//! (Möller-Trumbore), stopping at the first hit. Plain Rust on fixed-size arrays,
//! which the compiler vectorizes: SSE on any x86-64, AVX2 + FMA where the CPU has
//! them (one `target_feature` copy of the loop, chosen at construction). Children
//! are tested in stored order: the nearest box holds the surface the ray leaves,
//! which rarely blocks it (the widths and orders tried against Embree:
//! docs/RESULTS.md, "Shadow-ray throughput", `benches/rays.rs`).

use glam::{Vec3, Vec3A};
use obvhs::bvh2::Bvh2;
use obvhs::bvh2::node::Bvh2Node;
use obvhs::triangle::Triangle;

/// Child slot value: a leaf (the rest holds its packets), or nothing. An empty slot's
/// box is inverted (low +inf, high -inf), which no ray enters.
const LEAF: u32 = 1 << 31;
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
/// highs) and what each is.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
struct Node {
    bounds: [[f32; WIDTH]; 6],
    child: [u32; WIDTH],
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
};

/// Up to eight triangles, structure of arrays: a vertex and the two edges from it.
/// Unused lanes hold degenerate triangles, which nothing hits.
#[derive(Clone, Copy, Default)]
#[repr(C, align(32))]
struct Packet {
    v0: [[f32; LANES]; 3],
    e1: [[f32; LANES]; 3],
    e2: [[f32; LANES]; 3],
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
                for axis in 0..3 {
                    p.v0[axis][lane] = t.v0[axis];
                    p.e1[axis][lane] = e1[axis];
                    p.e2[axis][lane] = e2[axis];
                }
            }
            self.packets.push(p);
        }
        let count = self.packets.len() as u32 - first;
        // More than 8 packets per leaf or 2^28 packets: the builder would need smaller leaves.
        assert!(count <= 8 && first < 1 << PACKET_BITS, "leaf too large for the wide BVH");
        LEAF | ((count - 1) << PACKET_BITS) | first
    }

    /// Whether the ray from `origin` along `direction` (no zero component) meets
    /// nothing at a distance above 0.
    #[inline]
    pub(super) fn unoccluded(&self, origin: Vec3A, direction: Vec3) -> bool {
        #[cfg(target_arch = "x86_64")]
        if self.fma {
            #[allow(unsafe_code)]
            // SAFETY: `fma` is set only when the CPU has AVX2 and FMA.
            return unsafe { self.unoccluded_fma(origin, direction) };
        }
        self.traverse::<false, STACK>(origin, direction)
    }

    /// The same loop compiled for AVX2 + FMA: fused slab tests, three-operand SSE.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn unoccluded_fma(&self, origin: Vec3A, direction: Vec3) -> bool {
        self.traverse::<true, STACK>(origin, direction)
    }

    /// The traversal keeps `INLINE` nodes to visit in an array; past that (a tree
    /// deeper than any the builder makes for real meshes: each level adds at most 7)
    /// they spill to a Vec, so no node is ever dropped.
    #[inline(always)]
    fn traverse<const FMA: bool, const INLINE: usize>(&self, origin: Vec3A, direction: Vec3) -> bool {
        let o = origin.to_array();
        let d = direction.to_array();
        let inv = d.map(|x| 1.0 / x);
        // Per axis, which bound a ray meets first, and origin / direction for the slab test.
        let near: [usize; 3] = std::array::from_fn(|a| 2 * a + usize::from(inv[a] < 0.0));
        let o_inv: [f32; 3] = std::array::from_fn(|a| o[a] * inv[a]);
        let mut stack = [0u32; INLINE];
        let mut spilled: Vec<u32> = Vec::new(); // allocates only when used
        let mut depth = 1;
        loop {
            let index = match spilled.pop() {
                Some(index) => index,
                None if depth > 0 => {
                    depth -= 1;
                    stack[depth]
                }
                None => break,
            };
            let node = &self.nodes[index as usize];
            let mut t_near = [0.0f32; WIDTH];
            let mut t_far = [f32::INFINITY; WIDTH];
            for a in 0..3 {
                let (lo, hi) = (&node.bounds[near[a]], &node.bounds[near[a] ^ 1]);
                for i in 0..WIDTH {
                    // Plain comparisons: no NaN here, so no NaN handling either.
                    let (enter, exit) =
                        (mul_sub::<FMA>(lo[i], inv[a], o_inv[a]), mul_sub::<FMA>(hi[i], inv[a], o_inv[a]));
                    t_near[i] = if enter > t_near[i] { enter } else { t_near[i] };
                    t_far[i] = if exit < t_far[i] { exit } else { t_far[i] };
                }
            }
            for i in 0..WIDTH {
                if t_near[i] > t_far[i] {
                    continue;
                }
                let child = node.child[i];
                if child & LEAF == 0 {
                    if depth < INLINE {
                        stack[depth] = child;
                        depth += 1;
                    } else {
                        spilled.push(child);
                    }
                } else if child != EMPTY {
                    let first = (child & ((1 << PACKET_BITS) - 1)) as usize;
                    let count = ((child >> PACKET_BITS) & 7) as usize + 1;
                    if self.packets[first..first + count].iter().any(|p| p.hit(&o, &d)) {
                        return false;
                    }
                }
            }
        }
        true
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
    #[inline]
    fn hit(&self, o: &[f32; 3], d: &[f32; 3]) -> bool {
        let mut any = false;
        for i in 0..LANES {
            let (e1, e2) =
                ([self.e1[0][i], self.e1[1][i], self.e1[2][i]], [self.e2[0][i], self.e2[1][i], self.e2[2][i]]);
            let p = cross(d, &e2);
            let det = dot(&e1, &p);
            let s = [o[0] - self.v0[0][i], o[1] - self.v0[1][i], o[2] - self.v0[2][i]];
            let q = cross(&s, &e1);
            let inv = 1.0 / det;
            let u = dot(&s, &p) * inv;
            let v = dot(d, &q) * inv;
            let t = dot(&e2, &q) * inv;
            any |= det != 0.0 && u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && t < f32::INFINITY;
        }
        any
    }
}

/// `a b - c`, fused where the CPU has FMA (elsewhere `mul_add` is a slow library call).
#[inline(always)]
fn mul_sub<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, -c) } else { a * b - c }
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
        let bvh2 = obvhs::bvh2::builder::build_bvh2_from_tris(
            &triangles,
            obvhs::BvhBuildParams { max_prims_per_leaf: 8, ..obvhs::BvhBuildParams::medium_build() },
            &mut std::time::Duration::default(),
        );
        let wide = WideBvh::new(&bvh2, &triangles);
        let (mut blocked, mut rng) = (0, SplitMix::new(12));
        for _ in 0..4000 {
            let origin = Vec3A::new(rng.uniform(), rng.uniform(), rng.uniform()) * 4.5;
            let direction = Vec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5).normalize();
            let mut one = Packet::default();
            let brute = triangles.iter().any(|t| {
                let (e1, e2) = (t.v1 - t.v0, t.v2 - t.v0);
                for a in 0..3 {
                    (one.v0[a][0], one.e1[a][0], one.e2[a][0]) = (t.v0[a], e1[a], e2[a]);
                }
                one.hit(&origin.to_array(), &direction.to_array())
            });
            assert_eq!(wide.unoccluded(origin, direction), !brute, "ray from {origin} along {direction}");
            // The path of CPUs without AVX2 + FMA, whichever this one takes.
            assert_eq!(wide.traverse::<false, STACK>(origin, direction), !brute, "portable path, ray from {origin}");
            // A stack of one: every other node to visit spills, none is lost.
            assert_eq!(wide.traverse::<false, 1>(origin, direction), !brute, "spilling, ray from {origin}");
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
