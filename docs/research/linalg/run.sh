#!/usr/bin/env bash
# faer against nalgebra at the sizes of N = 32, 64 and 128 (n = N^2 texels), each
# run in its own process with its peak memory: trainer/README.md, "Linear algebra".
# usage: bash docs/research/linalg/run.sh   (from the repository root; a few minutes)
set -euo pipefail
cd "$(dirname "$0")"
cargo build --release --quiet
bin=target/release/nbf-linalg-sizes
run() { /usr/bin/time -f "  peak %M KB" "$bin" "$@" 2>&1; }
for n in 1024 2048; do run faer-eigen $n; run nalgebra-eigen $n; done
run faer-eigen 4096
for lib in faer nalgebra; do run $lib-qr 16384; run $lib-product 16384; done
