//! Shadow-ray throughput of the bake's tracer on dragon_vrip_res2 with its floor, at
//! N = 32 or `NBF_RAYS_RES` (one jittered ray per texel above the horizon, the bake's
//! own rays, in the bake's order), on one thread; with `--features embree`, Intel Embree 3 on the same rays in the same run
//! (`rtcOccluded1`, and `rtcOccluded1M` coherent streams of one vertex's rays) and the
//! ratios; each tracer once per round, best of 5 rounds.
//!
//! `[NBF_RAYS_RES=128] cargo bench -p nbf-trainer --bench rays [--features embree]`

use std::time::Instant;

use glam::Vec2;
use nbf_runtime::octahedral::Octahedral;
use nbf_trainer::io::mesh::{UpAxis, load};
use nbf_trainer::scene::raycast::RayScene;

#[cfg(feature = "embree")]
#[allow(unsafe_code)]
mod embree {
    unsafe extern "C" {
        fn nbf_embree_build(positions: *const f32, vertices: usize, triangles: *const u32, count: usize) -> i32;
        fn nbf_embree_occluded(origins: *const f32, directions: *const f32, count: usize, out: *mut u8);
        fn nbf_embree_occluded_streams(
            origins: *const f32,
            directions: *const f32,
            starts: *const usize,
            groups: usize,
            out: *mut u8,
        );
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

    /// One coherent stream per group `starts[g]..starts[g + 1]`.
    pub(crate) fn occluded_streams(
        origins: &[glam::Vec3],
        directions: &[glam::Vec3],
        starts: &[usize],
        out: &mut [u8],
    ) {
        assert!(origins.len() == directions.len() && out.len() == origins.len());
        assert!(starts.windows(2).all(|w| w[0] <= w[1]) && starts.last().is_some_and(|&e| e <= out.len()));
        // SAFETY: equal, checked lengths; every group lies inside the arrays.
        unsafe {
            nbf_embree_occluded_streams(
                origins.as_ptr().cast(),
                directions.as_ptr().cast(),
                starts.as_ptr(),
                starts.len() - 1,
                out.as_mut_ptr(),
            )
        }
    }

    pub(crate) fn release() {
        // SAFETY: called once after build.
        unsafe { nbf_embree_release() }
    }
}

/// Rounds of every tracer.
const ROUNDS: usize = 5;

/// How long `f` takes, in seconds.
fn seconds(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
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
    let scene = RayScene::new(&mesh.positions, &mesh.triangles);
    println!(
        "dragon_vrip_res2 + floor: {} triangles, BVH built in {:.2} s",
        scene.triangle_count(),
        build.elapsed().as_secs_f64()
    );
    // The bake's rays for every 25th vertex: one per texel above the horizon. At
    // another resolution (`NBF_RAYS_RES`, 32 by default) as many rays, from fewer
    // vertices.
    let n: u32 = std::env::var("NBF_RAYS_RES").ok().and_then(|v| v.parse().ok()).unwrap_or(32);
    let stride = 25 * (n as usize * n as usize / 1024).max(1);
    let offset = 1e-4 * mesh.scale();
    let (mut origins, mut directions) = (Vec::new(), Vec::new());
    // Where each vertex's rays start (they share its origin), and the end.
    let mut starts = Vec::new();
    for v in (0..mesh.positions.len()).step_by(stride) {
        starts.push(origins.len());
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
    starts.push(origins.len());
    let count = origins.len();
    let rate = |seconds: f64| count as f64 / seconds / 1e6;
    // Every tracer once per round, best of the rounds: a change of clock speed or a
    // neighbour's load during the run falls on all of them alike.
    #[cfg(feature = "embree")]
    embree::build(&mesh.positions, &mesh.triangles);
    let (mut single, mut cwbvh) = (vec![0u8; count], vec![0u8; count]);
    #[cfg(feature = "embree")]
    let (mut theirs, mut streams) = (vec![0u8; count], vec![0u8; count]);
    let mut best = [f64::INFINITY; 4];
    for _ in 0..ROUNDS {
        best[0] = best[0].min(seconds(|| {
            for ((o, d), out) in origins.iter().zip(&directions).zip(single.iter_mut()) {
                *out = u8::from(scene.unoccluded(*o, *d));
            }
        }));
        best[1] = best[1].min(seconds(|| {
            for ((o, d), out) in origins.iter().zip(&directions).zip(cwbvh.iter_mut()) {
                *out = u8::from(scene.unoccluded_cwbvh(*o, *d));
            }
        }));
        #[cfg(feature = "embree")]
        {
            best[2] = best[2].min(seconds(|| embree::occluded(&origins, &directions, &mut theirs)));
            best[3] = best[3].min(seconds(|| embree::occluded_streams(&origins, &directions, &starts, &mut streams)));
        }
    }
    let [single_rate, cwbvh_rate, _embree_rate, _stream_rate] = best.map(rate);
    let open = single.iter().filter(|&&x| x == 1).count();
    let agree = |a: &[u8], b: &[u8]| 100.0 * a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / count as f64;
    println!(
        "{count} rays ({:.1}% unoccluded), one thread, M rays/s, best of {ROUNDS} interleaved rounds:",
        100.0 * open as f64 / count as f64
    );
    println!("  nbf (eight-wide BVH)                        {single_rate:6.2}");
    println!(
        "  obvhs CWBVH                                 {cwbvh_rate:6.2}  (agree with nbf on {:.3}%)",
        agree(&single, &cwbvh)
    );
    #[cfg(feature = "embree")]
    {
        println!("  Embree 3 rtcOccluded1                       {_embree_rate:6.2}");
        println!("  Embree 3 rtcOccluded1M, coherent, per vertex {_stream_rate:5.2}");
        println!(
            "nbf / Embree rtcOccluded1 = {:.2}x, / Embree coherent streams = {:.2}x; they agree on {:.3}% of rays",
            single_rate / _embree_rate,
            single_rate / _stream_rate,
            agree(&single, &theirs)
        );
        embree::release();
    }
    #[cfg(not(feature = "embree"))]
    println!("(run with --features embree, after apt-get install libembree-dev, to measure Embree on the same rays)");
}
