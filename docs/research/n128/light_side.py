#!/usr/bin/env python3
"""How the light's projection at N = 128 is stored within 4 MiB (issue 35): the
choices of `trainer/src/export/wavelet.rs`, measured on held-out *training* maps.

The projection of nbf's pretrained coded model (4 clusters of 205 rows, 16,384
texels, 27 MB of f16) is taken through the tiled Haar transform (tiles of 32 x 32,
as `runtime/src/haar.rs`; orthonormal, so y = w . x = H(w) . H(x)) and truncated to
the 4 MiB budget in six ways: which coefficients a cluster keeps (the same for all
its rows, by the rows' energy; by that energy times the training maps' mean square
coefficient; or by the energy counted fully above the horizon and a tenth below, as
`nbf export` does) and how their values are stored (int8 with a scale per row:
twice the coefficients; or f16). Each is scored by the relative error of the
radiance, sum_k z_k y_k, over the dragon-independent statistics of the codes
(E[z_k^2] from each dimension's codebook, as if its levels were equally likely), under
  - held-out maps: the training set's last 4 of 16 maps (64 rotations each; the
    selection sees only the first 12), and
  - suns: 300 one-texel lights at random texels above the horizon (a sun anywhere
    in the sky).

  python3 docs/research/n128/light_side.py DENSE_BLOB ENVS

DENSE_BLOB: the pretrained model's blob with its dense projection,
  nbf export --model target/reference/n128/nbf_30/model.ckpt \
    --scene target/reference/n128/dragon.bake --pretrained --no-shared-budget \
    --out target/reference/n128/dragon_nbf_30_dense.nbf
ENVS: target/reference/n128/train_real.envs (scripts/reference.sh makes it).
Needs numpy; about 2 minutes and 2 GB.
"""
import struct
import sys

import numpy as np

N = 128
BUDGET = 4 * 2**20 - 60_000  # what the rest of the blob leaves, about


def sections(path):
    """(kind, index, role) -> (dtype code, shape, offset) of an nbf blob."""
    with open(path, "rb") as f:
        head = f.read(64)
        count = struct.unpack_from("<I", head, 32)[0]
        table = f.read(48 * count)
    out = {}
    for i in range(count):
        kind, index, role, dtype, rank = struct.unpack_from("<HHBBB", table, 48 * i)
        offset = struct.unpack_from("<Q", table, 48 * i + 8)[0]
        shape = struct.unpack_from("<4I", table, 48 * i + 24)[:rank]
        out[(kind, index, role)] = (dtype, shape, offset)
    return out


def tiled_haar(a):
    """The tiled Haar transform of the last two axes (N x N), FORMAT.md 1.4."""
    t = 32
    lead = a.shape[:-2]
    tiles = a.reshape(*lead, N // t, t, N // t, t).swapaxes(-3, -2).copy()
    s = t
    while s > 1:
        b = tiles[..., :s, :s]
        p, q = b[..., 0::2, 0::2], b[..., 0::2, 1::2]
        r, u = b[..., 1::2, 0::2], b[..., 1::2, 1::2]
        h = s // 2
        out = np.empty_like(b)
        out[..., :h, :h] = (p + q + r + u) / 2
        out[..., :h, h:] = (p - q + r - u) / 2
        out[..., h:, :h] = (p + q - r - u) / 2
        out[..., h:, h:] = (p - q - r + u) / 2
        tiles[..., :s, :s] = out
        s = h
    return tiles.reshape(*lead, -1)


def tiled_mean(a):
    """Per tiled Haar coefficient, the mean of `a` over its basis function's support."""
    t = 32
    tiles = a.reshape(N // t, t, N // t, t).swapaxes(-3, -2).copy()
    s = t
    while s > 1:
        b = tiles[..., :s, :s]
        m = (b[..., 0::2, 0::2] + b[..., 0::2, 1::2] + b[..., 1::2, 0::2] + b[..., 1::2, 1::2]) / 4
        h = s // 2
        out = np.empty_like(b)
        for rows in (slice(0, h), slice(h, s)):
            for cols in (slice(0, h), slice(h, s)):
                out[..., rows, cols] = m
        tiles[..., :s, :s] = out
        s = h
    return tiles.reshape(-1)


def main():
    blob, envs = sys.argv[1], sys.argv[2]
    table = sections(blob)
    dtype, (rows, texels), offset = table[(1, 0, 0)]
    assert dtype == 2 and texels == N * N, "a dense f16 projection at N = 128"
    w = np.fromfile(blob, np.float16, rows * texels, offset=offset).astype(np.float32)
    _, (clusters, block), offset = table[(5, 0, 3)]
    widths = np.fromfile(blob, np.uint8, clusters * block, offset=offset).astype(int)
    _, (entries,), offset = table[(5, 0, 4)]
    book = np.fromfile(blob, np.float32, entries, offset=offset)
    bounds = np.concatenate([[0], np.cumsum(2**widths)])
    var = np.array([np.mean(book[a:b] ** 2) for a, b in zip(bounds[:-1], bounds[1:])])
    wh = tiled_haar(w.reshape(rows, N, N))
    # The environment set: energy [maps, 3] then radiance_hat [3 * maps, N^2] (x_t),
    # where `nbf inspect` puts them for reference.sh's set of 1,024 maps.
    import os

    assert os.path.getsize(envs) == 167_744 + 3072 * N * N * 4, "reference.sh's train_real.envs at N = 128"
    x = np.memmap(envs, np.float32, "r", offset=167_744, shape=(3072, N * N))
    maps = x.reshape(1024, 3, N * N)
    train = tiled_haar(np.asarray(maps[:768:3]).reshape(-1, N, N))
    held_out = tiled_haar(np.asarray(maps[768::2]).reshape(-1, N, N))
    # Texel centres above the horizon: the octahedral map's inner diamond (y >= 0).
    u = (np.arange(N) + 0.5) / N * 2 - 1
    above = (1 - np.abs(u)[None, :] - np.abs(u)[:, None] >= 0).astype(np.float32)
    rng = np.random.default_rng(0)
    suns = np.zeros((300, N * N), np.float32)
    suns[np.arange(300), rng.choice(np.flatnonzero(above.ravel()), 300)] = N * N
    suns = tiled_haar(suns.reshape(300, N, N))
    light_weight = (train**2).mean(0)
    sky_weight = 0.1 + 0.9 * tiled_mean(above)

    def error(kept, h):
        y = h @ wh.T
        e = h @ kept.T - y
        return np.sqrt((e**2 * var).sum() / (y**2 * var).sum())

    def int8(a):
        s = np.abs(a).max(1, keepdims=True) / 127 + 1e-30
        return np.round(a / s) * s

    def f16(a):
        return a.astype(np.float16).astype(np.float32)

    print(f"{rows} rows in {clusters} clusters, {texels} coefficients each; budget {BUDGET} bytes")
    print("| selection | values | kept per cluster | held-out maps | suns |")
    print("|---|---|---|---|---|")
    for values, size, store in (("int8", 1, int8), ("f16", 2, f16)):
        keep = BUDGET // clusters // (block * size + 2)
        for name, weight in (
            ("rows' energy", np.ones(texels)),
            ("x training maps' energy", light_weight),
            ("a tenth below the horizon", sky_weight),
        ):
            kept = np.zeros_like(wh)
            for c in range(clusters):
                part = wh[c * block : (c + 1) * block]
                support = np.argsort(-((part**2).sum(0) * weight))[:keep]
                kept[c * block : (c + 1) * block, support] = part[:, support]
            kept = store(kept)
            print(f"| {name} | {values} | {keep} | {error(kept, held_out):.4f} | {error(kept, suns):.4f} |")


if __name__ == "__main__":
    main()
