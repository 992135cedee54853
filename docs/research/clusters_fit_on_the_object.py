from lw import *
import sys
vals = {n: Val(n + '64', R + 'valreal.envs', cov=n) for n in VAL_OBJ}
Wtr, _ = lights(R + 'trainsel_nosun.envs')
lam = 3.0
def fit_clusters(X, Wt, C, iters=3):
    mean0, enc0, dec0 = light_weighted_basis(X, Wt, Wtr, 255, lam)
    if C == 1:
        assign = torch.zeros(X.shape[0], dtype=torch.long)
    else:
        P = (X - mean0) @ enc0[:, :16]
        cent = kmeans(P[::2], C, iters=30); assign = torch.cdist(P, cent).argmin(1)
    for it in range(iters if C > 1 else 1):
        models = []
        for c in range(C):
            sel = assign == c
            m, e, dd = light_weighted_basis(X[sel], Wt[sel], Wtr, 255, lam)
            S = (X[sel] - m) @ e
            idx = torch.multinomial(Wt[sel], 20000, replacement=True, generator=torch.Generator().manual_seed(1))
            bits, books = allocate(S[idx], 512 - (8 if C > 1 else 0), None, max_bits=8)
            models.append((m, e, dd, books, int((bits > 0).sum())))
        if C == 1: break
        errs = []
        for (m, e, dd, books, _) in models:
            c = (X - m) @ e; errs.append(((c - quant_books(c, books)) ** 2).sum(1))
        assign = torch.stack(errs, 1).argmin(1)
    return models
def pred(models, v):
    errs = []
    for (m, e, dd, books, _) in models:
        c = (v.T - m) @ e; errs.append(((c - quant_books(c, books)) ** 2).sum(1))
    a = torch.stack(errs, 1).argmin(1)
    y = torch.zeros(v.W.shape[0], v.T.shape[0], 3)
    for ci, (m, e, dd, books, _) in enumerate(models):
        idx = (a == ci).nonzero().squeeze(1)
        if len(idx) == 0: continue
        vv = type('o', (), {})(); vv.T = v.T[idx]; vv.W = v.W
        y[:, idx] = predict(vv, m, e, dd, lambda c: quant_books(c, books))
    return y
for n in VAL_OBJ:
    v = vals[n]
    w = vertex_areas(n); w = w / w.mean()
    mean, B = pca_fit(v.T, 64); r0 = v.score(pca_predict(v.T, v.W, mean, B, True))[0]
    means, bases, _ = cpca_fit(v.T, 8, 63); r1 = v.score(cpca_predict(v.T, v.W, means, bases))[0]
    out = [f'PCA64 int8 scene {r0:.3f}', f'CPCA8 scene {r1:.3f}']
    for C in [1, 2]:
        models = fit_clusters(v.T, w, C)
        out.append(f'LW C={C} scene {v.score(pred(models, v))[0]:.3f} dims {[m[4] for m in models]}')
    print(n, ' | '.join(out), flush=True)
