//! Shadow-ray throughput of the bake's tracer on dragon_vrip_res2 with its floor, at
//! N = 32 (one jittered ray per texel above the horizon, the bake's own rays), on
//! one thread; with `--features embree`, Intel Embree 3 on the same rays in the same
//! run (`rtcOccluded1`, one thread) and the ratio.
//!
//! `cargo bench -p nbf-trainer --bench rays [--features embree]`

use std::time::Instant;

use glam::Vec2;
use nbf_runtime::octahedral::Octahedral;
use nbf_trainer::mesh::{UpAxis, load};
use nbf_trainer::raycast::Scene;

#[cfg(feature = "embree")]
#[allow(unsafe_code)]
mod embree {
    unsafe extern "C" {
        fn nbf_embree_build(positions: *const f32, vertices: usize, triangles: *const u32, count: usize) -> i32;
        fn nbf_embree_occluded(origins: *const f32, directions: *const f32, count: usize, out: *mut u8);
        fn nbf_embree_release();
    }

    pub(crate) fn build(positions: &[glam::Vec3], triangles: &[[u32; 3]]) {
        // SAFETY: the slices are valid for the lengths given; Embree copies them.
        let ok = unsafe {
            nbf_embree_build(positions.as_ptr().cast(), positions.len(), triangles.as_ptr().cast(), triangles.len())
        };
        assert_eq!(ok, 1, "Embree device creation failed");
    }

    pub(crate) fn occluded(origins: &[glam::Vec3], directions: &[glam::Vec3], out: &mut [u8]) {
        assert!(origins.len() == directions.len() && out.len() == origins.len());
        // SAFETY: three slices of equal, checked length.
        unsafe { nbf_embree_occluded(origins.as_ptr().cast(), directions.as_ptr().cast(), out.len(), out.as_mut_ptr()) }
    }

    pub(crate) fn release() {
        // SAFETY: called once after build.
        unsafe { nbf_embree_release() }
    }
}

/// Best of `runs` timings of `f`, in seconds.
fn best_of(runs: usize, mut f: impl FnMut()) -> f64 {
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let root =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets/meshes/dragon_vrip_res2.ply.gz");
    if !root.exists() {
        eprintln!("skipping: {} is absent (../shared/assets)", root.display());
        return;
    }
    let (mut mesh, _) = load(&root, UpAxis::Y).unwrap();
    mesh.add_floor(3.0, 64);
    let build = Instant::now();
    let scene = Scene::new(&mesh.positions, &mesh.triangles);
    println!(
        "dragon_vrip_res2 + floor: {} triangles, BVH built in {:.2} s",
        scene.triangle_count(),
        build.elapsed().as_secs_f64()
    );
    // The bake's rays for every 25th vertex: one per texel above the horizon.
    let n = 32u32;
    let offset = 1e-4 * mesh.scale();
    let (mut origins, mut directions) = (Vec::new(), Vec::new());
    for v in (0..mesh.positions.len()).step_by(25) {
        let (p, normal) = (mesh.positions[v], mesh.normals[v]);
        for t in 0..n * n {
            let jitter = Vec2::new(
                ((v as u32 * 7919 + t * 104_729) % 997) as f32 / 997.0,
                ((t * 7 + v as u32) % 991) as f32 / 991.0,
            );
            let q =
                Vec2::new(((t % n) as f32 + jitter.x) / n as f32, ((t / n) as f32 + jitter.y) / n as f32) * 2.0 - 1.0;
            let d = Octahedral::decode(q);
            if normal.dot(d) > 0.0 {
                origins.push(p + normal * offset);
                directions.push(d);
            }
        }
    }
    let count = origins.len();
    let mut ours = vec![0u8; count];
    let seconds = best_of(3, || {
        for ((o, d), out) in origins.iter().zip(&directions).zip(ours.iter_mut()) {
            *out = u8::from(scene.unoccluded(*o, *d));
        }
    });
    let our_rate = count as f64 / seconds;
    let open = ours.iter().filter(|&&x| x == 1).count();
    println!(
        "{count} rays ({:.1}% unoccluded): nbf (obvhs CWBVH) {:.2} M rays/s on one thread",
        100.0 * open as f64 / count as f64,
        our_rate / 1e6
    );
    #[cfg(feature = "embree")]
    {
        embree::build(&mesh.positions, &mesh.triangles);
        let mut theirs = vec![0u8; count];
        let seconds = best_of(3, || embree::occluded(&origins, &directions, &mut theirs));
        let embree_rate = count as f64 / seconds;
        let agree = ours.iter().zip(&theirs).filter(|(a, b)| a == b).count();
        println!(
            "Embree 3 rtcOccluded1 {:.2} M rays/s on one thread; nbf / Embree = {:.2}x; the two agree on {:.3}% of rays",
            embree_rate / 1e6,
            our_rate / embree_rate,
            100.0 * agree as f64 / count as f64
        );
        embree::release();
    }
    #[cfg(not(feature = "embree"))]
    println!("(run with --features embree, after apt-get install libembree-dev, to measure Embree on the same rays)");
}
