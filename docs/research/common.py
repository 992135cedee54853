import numpy as np, torch, time
import nbfdata as d
torch.set_num_threads(2)
import os
R = os.environ.get('NBF_RESEARCH_DIR', 'target/research') + '/'
DW = torch.tensor(d.solid_angles(32), dtype=torch.float32)
TRAIN_SEL = ['bunny', 'bull', 'camel', 'homer', 'bear', 'man']
VAL_OBJ = ['lion', 'diplodocus']
ALL_TRAIN = ['bunny', 'bull', 'camel', 'lion', 'homer', 'bear', 'diplodocus', 'man']

def transfer(name):
    a, m = d.load(R + name + '.bake')
    return torch.from_numpy(np.asarray(a['transfer'], dtype=np.float32)), a, m

def train_set(names):
    return torch.cat([transfer(n)[0] for n in names])

def lights(path, maps=None):
    e, m = d.load(path)
    L = torch.from_numpy(np.asarray(e['radiance_hat'], dtype=np.float32))
    E = torch.from_numpy(np.asarray(e['energy'], dtype=np.float32))
    if maps is not None:
        idx = torch.tensor([3 * i + c for i in maps for c in range(3)])
        L, E = L[idx], E[maps]
    W = L * DW  # weights w_t = Lhat dw
    return W.reshape(-1, 3, W.shape[1]), E  # [M,3,T], [M,3]

def quantize_cols(x):
    """nbf's per-dimension asymmetric int8 (format/src/quant.rs)."""
    lo = torch.clamp(x.min(0).values, max=0); hi = torch.clamp(x.max(0).values, min=0)
    scale = torch.clamp((hi - lo) / 255.0, min=1e-30)
    zp = torch.clamp(torch.round(-128.0 - lo / scale), -128, 127)
    q = torch.clamp(torch.round(x / scale) + zp, -128, 127)
    return scale * (q - zp)

class Val:
    """A validation scene: converged transfer, scorer, lights."""
    def __init__(self, name, envs, maps=None, cov=None):
        self.T, a, m = transfer(name)
        self.scorer = d.Scorer(R + (cov or name.rstrip('0123456789')) + '.cov')
        self.W, self.E = lights(envs, maps)
        self.y = torch.einsum('vt,mct->mvc', self.T, self.W)  # [M,V,3]
        self.floor = m['floor_first_vertex']
    def score(self, yhat, albedo=0.8):
        """yhat [M,V,3] -> (mean 8-bit rmse, mean relative rmse, per-map rmse)"""
        rm, rel = [], []
        for i in range(self.W.shape[0]):
            s = albedo / np.pi * self.E[i]
            ref = (self.y[i] * s).numpy(); pr = (yhat[i] * s).numpy()
            rm.append(self.scorer.rmse(pr, ref))
            rel.append(float(np.sqrt(((pr - ref) ** 2).sum() / (ref ** 2).sum())))
        return float(np.mean(rm)), float(np.mean(rel)), rm

def pca_fit(X, k, center=True):
    mean = X.mean(0) if center else torch.zeros(X.shape[1])
    Xc = X - mean
    C = (Xc.T.double() @ Xc.double()) / X.shape[0]
    evals, evecs = torch.linalg.eigh(C)
    B = evecs[:, -k:].flip(1).float()
    return mean, B

def pca_predict(T, W, mean, B, int8=True):
    c = (T - mean) @ B
    if int8: c = quantize_cols(c)
    lb = torch.einsum('mct,tk->mck', W, B)
    lm = torch.einsum('mct,t->mc', W, mean)
    return torch.einsum('vk,mck->mvc', c, lb) + lm[:, None, :]

def texel_dirs(n=32, sub=8):
    """Directions of sub x sub points per texel, uniform in the octahedral square (as the bake samples)."""
    s = (np.arange(sub) + 0.5) / sub
    i = np.arange(n)
    u = ((i[:, None] + s[None, :]).reshape(-1)) / n * 2 - 1  # n*sub
    U, V = np.meshgrid(u, u)  # V rows j
    D = d.octa_dir(U, V)  # 3, n*sub, n*sub
    D = D.reshape(3, n, sub, n, sub).transpose(1, 3, 2, 4, 0).reshape(n * n, sub * sub, 3)
    return torch.tensor(D, dtype=torch.float32)

_TD = None
def cosine_transfer(normals):
    """C_t(n): the unoccluded T' = mean over texel of max(0, n.w), [V, T]."""
    global _TD
    if _TD is None: _TD = texel_dirs()
    out = []
    for nb in torch.split(normals, 2048):
        out.append(torch.clamp(torch.einsum('vc,tsc->vts', nb, _TD), min=0).mean(-1))
    return torch.cat(out)

def normals(name):
    a, m = d.load(R + name + '.bake')
    return torch.from_numpy(np.asarray(a['normals'], dtype=np.float32))

def cpca_fit(X, clusters, k, iters=8, seed=0, init=None):
    """Sloan et al. 2003: alternate per-cluster PCA (mean + k basis) and reassignment
    to the cluster with the least reconstruction error."""
    g = torch.Generator().manual_seed(seed)
    V = X.shape[0]
    if init is None:
        # k-means++-ish init on a PCA-16 projection
        m16, B16 = pca_fit(X[::max(1, V // 20000)], 16)
        P = (X - m16) @ B16
        cent = P[torch.randint(V, (clusters,), generator=g)]
        for _ in range(10):
            a = torch.cdist(P, cent).argmin(1)
            cent = torch.stack([P[a == c].mean(0) if (a == c).any() else cent[c] for c in range(clusters)])
        assign = a
    else:
        assign = init
    for it in range(iters):
        means, bases = [], []
        for c in range(clusters):
            Xc = X[assign == c]
            if Xc.shape[0] <= k:
                Xc = X[torch.randint(V, (k + 1,), generator=g)]
            m, B = pca_fit(Xc, k)
            means.append(m); bases.append(B)
        err = cpca_errors(X, means, bases)
        new = err.argmin(1)
        changed = (new != assign).float().mean().item()
        assign = new
        if changed < 1e-3: break
    return means, bases, assign

def cpca_errors(X, means, bases):
    out = []
    for m, B in zip(means, bases):
        e = []
        for xb in torch.split(X, 8192):
            xc = xb - m
            e.append((xc * xc).sum(1) - ((xc @ B) ** 2).sum(1))
        out.append(torch.cat(e))
    return torch.stack(out, 1)

def cpca_predict(T, W, means, bases, int8=True):
    assign = cpca_errors(T, means, bases).argmin(1)
    yhat = torch.zeros(W.shape[0], T.shape[0], 3)
    k = bases[0].shape[1]
    coef = torch.zeros(T.shape[0], k)
    for c, (m, B) in enumerate(zip(means, bases)):
        idx = (assign == c).nonzero().squeeze(1)
        if len(idx) == 0: continue
        coef[idx] = (T[idx] - m) @ B
    if int8: coef = quantize_cols(coef)  # one scale per dimension over the scene, as nbf
    for c, (m, B) in enumerate(zip(means, bases)):
        idx = (assign == c).nonzero().squeeze(1)
        if len(idx) == 0: continue
        lb = torch.einsum('mct,tk->mck', W, B); lm = torch.einsum('mct,t->mc', W, m)
        yhat[:, idx] = torch.einsum('vk,mck->mvc', coef[idx], lb) + lm[:, None, :]
    return yhat

def quantize_bits(x, bits, clip=None):
    """Per-dimension uniform quantizer with 2^bits levels over [lo, hi] (bits may vary per dim).
    clip: if set, range is mean +- clip*std instead of min..max."""
    bits = torch.as_tensor(bits).expand(x.shape[1]).float()
    if clip is None:
        lo, hi = x.min(0).values, x.max(0).values
    else:
        mu, sd = x.mean(0), x.std(0)
        lo, hi = torch.maximum(mu - clip * sd, x.min(0).values), torch.minimum(mu + clip * sd, x.max(0).values)
    levels = 2 ** bits - 1
    scale = torch.clamp((hi - lo) / levels, min=1e-30)
    q = torch.clamp(torch.round((x - lo) / scale), torch.zeros_like(levels), levels)
    out = lo + q * scale
    return torch.where(bits > 0, out, torch.zeros_like(out) + x.mean(0) * 0)

def pca_predict_bits(T, W, mean, B, bits, clip=None):
    c = quantize_bits((T - mean) @ B, bits, clip)
    lb = torch.einsum('mct,tk->mck', W, B); lm = torch.einsum('mct,t->mc', W, mean)
    return torch.einsum('vk,mck->mvc', c, lb) + lm[:, None, :]

def waterfill(var, total_bits, max_bits=8):
    """Reverse water-filling: integer bits per component, sum <= total_bits."""
    var = torch.as_tensor(var, dtype=torch.float64)
    lo, hi = 1e-12, float(var.max())
    for _ in range(100):
        th = (lo * hi) ** 0.5
        b = torch.clamp(torch.round(0.5 * torch.log2(var / th)), 0, max_bits)
        if b.sum() > total_bits: lo = th
        else: hi = th
    b = torch.clamp(torch.round(0.5 * torch.log2(var / hi)), 0, max_bits)
    return b.int()

def vertex_areas(name):
    a, m = d.load(R + name + '.bake')
    P = torch.from_numpy(np.asarray(a['positions'], dtype=np.float32)).double()
    F = torch.from_numpy(np.asarray(a['triangles']).astype(np.int64))
    ar = 0.5 * torch.linalg.norm(torch.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]], dim=1), dim=1)
    out = torch.zeros(P.shape[0], dtype=torch.float64)
    for k in range(3): out.index_add_(0, F[:, k], ar / 3)
    return out.float()

def lloyd_max(x, levels, iters=30):
    """1-D Lloyd-Max codebook for samples x (sorted init by quantiles)."""
    q = torch.quantile(x, (torch.arange(levels, dtype=torch.float32) + 0.5) / levels)
    for _ in range(iters):
        edges = (q[1:] + q[:-1]) / 2
        idx = torch.bucketize(x, edges)
        s = torch.zeros(levels).index_add_(0, idx, x); c = torch.zeros(levels).index_add_(0, idx, torch.ones_like(x))
        q = torch.where(c > 0, s / c.clamp(min=1), q)
        q, _ = torch.sort(q)
    edges = (q[1:] + q[:-1]) / 2
    idx = torch.bucketize(x, edges)
    return q, float(((x - q[idx]) ** 2).mean())

def lm_apply(x, q):
    if len(q) == 1: return torch.full_like(x, float(q[0]))
    edges = (q[1:] + q[:-1]) / 2
    return q[torch.bucketize(x, edges)]

def allocate(coef, total_bits, light_w=None, max_bits=8, min_bits=0, sample=20000):
    """Greedy bit allocation with Lloyd-Max codebooks: coef [V,k] training coefficients.
    light_w [k]: weight of each component's squared error (light second moment). Returns bits, codebooks."""
    V, k = coef.shape
    sub = coef[torch.randperm(V)[:sample]]
    lw = torch.ones(k) if light_w is None else light_w
    books = [[None] * (max_bits + 1) for _ in range(k)]
    D = torch.zeros(k, max_bits + 1)
    for i in range(k):
        x = sub[:, i]
        books[i][0] = torch.tensor([0.0]); D[i, 0] = float((x ** 2).mean())  # coefficient dropped (mean 0 basis)
        for b in range(1, max_bits + 1):
            q, dist = lloyd_max(x, 2 ** b); books[i][b] = q; D[i, b] = dist
    D = D * lw[:, None]
    bits = torch.full((k,), min_bits, dtype=torch.long)
    used = int(bits.sum())
    while used < total_bits:
        gain = torch.where(bits < max_bits, D[torch.arange(k), bits] - D[torch.arange(k), (bits + 1).clamp(max=max_bits)], torch.tensor(-1.0))
        i = int(gain.argmax())
        if gain[i] <= 0: break
        bits[i] += 1; used += 1
    return bits, [books[i][int(bits[i])] for i in range(k)]

def quant_books(coef, books):
    return torch.stack([lm_apply(coef[:, i], books[i]) for i in range(coef.shape[1])], 1)

def light_moment(W, B):
    """E[l_i^2] over training lights: W [M,3,T] weights, B [T,k]"""
    l = torch.einsum('mct,tk->mck', W, B).reshape(-1, B.shape[1])
    return (l ** 2).mean(0)

def kmeans(x, k, iters=25, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = x[torch.randperm(x.shape[0], generator=g)[:k]].clone()
    for _ in range(iters):
        a = torch.cdist(x, c).argmin(1)
        s = torch.zeros_like(c).index_add_(0, a, x); n = torch.zeros(k).index_add_(0, a, torch.ones(x.shape[0]))
        empty = n == 0
        c = torch.where(empty[:, None], x[torch.randint(x.shape[0], (k,), generator=g)], s / n.clamp(min=1)[:, None])
    return c

def groups_from_bits(bits, per=8):
    groups, cur, acc = [], [], 0
    for i, b in enumerate(bits.tolist()):
        if b == 0: break
        if acc + b > per and cur:
            groups.append(cur); cur, acc = [], 0
        cur.append(i); acc += b
    if cur: groups.append(cur)
    return groups

def pq_fit(coef, groups, levels=256):
    return [kmeans(coef[:, g], levels) for g in groups]

def pq_apply(coef, groups, books):
    out = torch.zeros(coef.shape[0], sum(len(g) for g in groups))
    for g, c in zip(groups, books):
        out[:, g] = c[torch.cdist(coef[:, g], c).argmin(1)]
    return out


def area_weights(names):
    """Every vertex's area over its object's mean area, objects in order."""
    return torch.cat([(lambda a: a / a.mean())(vertex_areas(n)) for n in names])


def reporter(vals):
    """A printer of one line per method: each validation object's 8-bit RMSE (and
    relative RMSE) and their mean, for predictions made in the order of `vals`."""
    def report(name, preds):
        res = [v.score(p) for v, p in zip(vals, preds)]
        print(f'{name:55s} ' + '  '.join(f'{n}: {r[0]:.3f} (rel {r[1]:.4f})' for n, r in zip(VAL_OBJ, res)) + f'  mean {np.mean([r[0] for r in res]):.3f}', flush=True)
    return report


def wpca(X, w, k):
    """Area-weighted PCA: the weighted mean and the k leading directions."""
    mean = (X * w[:, None]).sum(0) / w.sum()
    Xc = (X - mean) * w.sqrt()[:, None]
    C = Xc.T.double() @ Xc.double() / w.sum()
    e, v = torch.linalg.eigh(C); return mean, v[:, -k:].flip(1).float()

def pred_coef(v, mean, B, c):
    lb = torch.einsum('mct,tk->mck', v.W, B); lm = torch.einsum('mct,t->mc', v.W, mean)
    return torch.einsum('vk,mck->mvc', c, lb) + lm[:, None, :]
