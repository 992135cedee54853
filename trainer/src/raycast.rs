//! Occlusion queries against a triangle scene, on obvhs's compressed wide BVH (CWBVH,
//! eight children per node, SIMD node tests).

use glam::{Vec3, Vec3A};
use obvhs::cwbvh::CwBvh;
use obvhs::ray::Ray;
use obvhs::triangle::Triangle;

/// A static triangle scene for shadow rays.
pub struct Scene {
    bvh: CwBvh,
    /// Triangles in BVH order, so a leaf's primitive index reads them directly.
    triangles: Vec<Triangle>,
}

impl Scene {
    /// Builds the BVH (in parallel) over `triangles` of `positions`.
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
        let triangles = bvh.primitive_indices.iter().map(|&i| tris[i as usize]).collect();
        Self { bvh, triangles }
    }

    /// Whether the ray from `origin` along unit `direction` escapes to infinity.
    #[inline]
    pub fn unoccluded(&self, origin: Vec3, direction: Vec3) -> bool {
        // obvhs 0.4 misses every triangle along a direction with an exactly zero
        // component (measured: straight down through a closed box escaped); a
        // component of 1e-30 instead does not change the direction in f32.
        let direction = Vec3::select(direction.cmpeq(Vec3::ZERO), Vec3::splat(1e-30), direction);
        let ray = Ray::new(origin.into(), direction.into(), 0.0, f32::INFINITY);
        self.bvh.ray_traverse_miss(ray, |ray, id| self.triangles[id].intersect(ray))
    }

    /// Triangles in the scene.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }
}
