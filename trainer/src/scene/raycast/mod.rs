//! Ray queries against a triangle scene: shadow rays on our eight-wide BVH (`wide`),
//! nearest hits (for pictures) on obvhs's compressed wide BVH (CWBVH).

mod wide;

use glam::{Vec3, Vec3A};
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;

use self::wide::WideBvh;

/// A static triangle scene for shadow rays.
pub struct RayScene {
    bvh: CwBvh,
    occlusion: WideBvh,
    /// Triangles in BVH order, so a leaf's primitive index reads them directly.
    triangles: Vec<Triangle>,
    /// The mesh's index of each triangle in BVH order.
    order: Vec<u32>,
}

/// The nearest surface a ray meets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Index of the triangle in the mesh.
    pub triangle: u32,
    /// Barycentric weights of its three vertices.
    pub weights: [f32; 3],
    /// Distance along the ray.
    pub t: f32,
}

impl RayScene {
    /// Builds the BVHs (in parallel) over `triangles` of `positions`.
    pub fn new(positions: &[Vec3], triangles: &[[u32; 3]]) -> Self {
        let tris: Vec<Triangle> = triangles
            .iter()
            .map(|t| {
                let [v0, v1, v2] = t.map(|i| Vec3A::from(positions[i as usize]));
                Triangle { v0, v1, v2 }
            })
            .collect();
        let bvh = obvhs::cwbvh::builder::build_cwbvh_from_tris(
            &tris,
            obvhs::BvhBuildParams::medium_build(),
            &mut std::time::Duration::default(),
        );
        let bvh2 = obvhs::bvh2::builder::build_bvh2_from_tris(&tris, wide::BUILD, &mut std::time::Duration::default());
        let occlusion = WideBvh::new(&bvh2, &tris);
        let triangles = bvh.primitive_indices.iter().map(|&i| tris[i as usize]).collect();
        let order = bvh.primitive_indices.clone();
        Self { bvh, occlusion, triangles, order }
    }

    /// Whether the ray from `origin` along unit `direction` escapes to infinity.
    #[inline]
    pub fn unoccluded(&self, origin: Vec3, direction: Vec3) -> bool {
        self.occlusion.unoccluded(origin.into(), nudged(direction))
    }

    /// [`RayScene::unoccluded`] on obvhs's CWBVH, which the benchmark compares with.
    pub fn unoccluded_cwbvh(&self, origin: Vec3, direction: Vec3) -> bool {
        let ray = Ray::new(origin.into(), nudged(direction).into(), 0.0, f32::INFINITY);
        self.bvh.ray_traverse_miss(ray, |ray, id| self.triangles[id].intersect(ray))
    }

    /// The nearest triangle along the ray from `origin` along unit `direction`.
    pub fn closest_hit(&self, origin: Vec3, direction: Vec3) -> Option<Hit> {
        let direction = nudged(direction);
        let ray = Ray::new(origin.into(), direction.into(), 0.0, f32::INFINITY);
        let mut hit = RayHit::none();
        if !self.bvh.ray_traverse(ray, &mut hit, |ray, id| self.triangles[id].intersect(ray)) {
            return None;
        }
        let tri = self.triangles[hit.primitive_id as usize];
        let p = Vec3A::from(origin) + Vec3A::from(direction) * hit.t;
        // Each vertex's weight is the area of the sub-triangle facing it.
        let (a, b) = (tri.v1 - tri.v0, tri.v2 - tri.v0);
        let normal = a.cross(b);
        let area = normal.length_squared().max(f32::MIN_POSITIVE);
        let w1 = (p - tri.v0).cross(b).dot(normal) / area;
        let w2 = a.cross(p - tri.v0).dot(normal) / area;
        let weights = [1.0 - w1 - w2, w1, w2];
        Some(Hit { triangle: self.order[hit.primitive_id as usize], weights, t: hit.t })
    }

    /// Triangles in the scene.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }
}

/// No exactly zero component: obvhs 0.4 misses every triangle along such a direction
/// (measured: straight down through a closed box escaped), and the wide BVH's slab
/// test divides by each component. 1e-30 does not change the direction in f32.
#[inline]
fn nudged(direction: Vec3) -> Vec3 {
    Vec3::select(direction.cmpeq(Vec3::ZERO), Vec3::splat(1e-30), direction)
}
