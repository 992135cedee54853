//! One factorization or product of faer or nalgebra at one size, timed: `nbf-linalg-sizes
//! WHAT N`, WHAT one of `{faer,nalgebra}-{eigen,qr,product}`. `eigen`: the symmetric
//! eigendecomposition of an N x N matrix (the light-weighted basis of N^2 = n texels);
//! `qr`: the thin Q of N x 64, ten times (subspace iteration's orthonormalization);
//! `product`: N x N times N x 64 in f32, five times (its product).

use std::time::Instant;

/// A symmetric matrix of pseudo-random entries, row-major.
fn symmetric(n: usize) -> Vec<f64> {
    let mut s = 7u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s % 1_000_000) as f64 / 1e6 - 0.5
    };
    let a: Vec<f64> = (0..n * n).map(|_| next()).collect();
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let v = a[i * n + j] + a[j * n + i];
            (m[i * n + j], m[j * n + i]) = (v, v);
        }
    }
    m
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (what, n): (&str, usize) = match args.as_slice() {
        [_, what, n] => (what.as_str(), n.parse().expect("N is a number")),
        _ => panic!("usage: nbf-linalg-sizes WHAT N"),
    };
    let k = 64;
    // The eigendecompositions take a symmetric matrix; the others any values.
    let eigen = what.ends_with("eigen");
    let m = symmetric(if eigen { n } else { 2048 });
    let value = |i: usize, j: usize| if eigen { m[i * n + j] } else { m[(i * 31 + j) % m.len()] };
    let start = Instant::now();
    match what {
        "faer-eigen" => {
            let a = faer::Mat::<f64>::from_fn(n, n, value);
            let e = a.self_adjoint_eigen(faer::Side::Lower).expect("converges");
            std::hint::black_box(e.U()[(0, 0)]);
        }
        "nalgebra-eigen" => {
            let a = nalgebra::DMatrix::from_fn(n, n, value);
            std::hint::black_box(nalgebra::SymmetricEigen::new(a).eigenvalues[0]);
        }
        "faer-qr" => {
            let a = faer::Mat::<f64>::from_fn(n, k, value);
            for _ in 0..10 {
                std::hint::black_box(a.qr().compute_thin_Q()[(0, 0)]);
            }
        }
        "nalgebra-qr" => {
            let a = nalgebra::DMatrix::<f64>::from_fn(n, k, value);
            for _ in 0..10 {
                std::hint::black_box(a.clone().qr().q()[(0, 0)]);
            }
        }
        "faer-product" => {
            let a = faer::Mat::<f32>::from_fn(n, n, |i, j| value(i, j) as f32);
            let b = faer::Mat::<f32>::from_fn(n, k, |i, j| (i + j) as f32 * 1e-3);
            let start = Instant::now();
            for _ in 0..5 {
                std::hint::black_box((&a * &b)[(0, 0)]);
            }
            println!("{what} {n}: {:.3} s", start.elapsed().as_secs_f64());
            return;
        }
        "nalgebra-product" => {
            let a = nalgebra::DMatrix::<f32>::from_fn(n, n, |i, j| value(i, j) as f32);
            let b = nalgebra::DMatrix::<f32>::from_fn(n, k, |i, j| (i + j) as f32 * 1e-3);
            let start = Instant::now();
            for _ in 0..5 {
                std::hint::black_box((&a * &b)[(0, 0)]);
            }
            println!("{what} {n}: {:.3} s", start.elapsed().as_secs_f64());
            return;
        }
        _ => panic!("unknown WHAT {what}"),
    }
    println!("{what} {n}: {:.3} s", start.elapsed().as_secs_f64());
}
