from lw import *
import sys
X = train_set(TRAIN_SEL)
vals = {n: Val(n + '64', R + 'valreal.envs', cov=n) for n in VAL_OBJ}
Wt = area_weights(TRAIN_SEL)
Wtr, _ = lights(R + 'trainsel_nosun.envs')
lam = float(sys.argv[2]); C = int(sys.argv[1])
def rep(name, f):
    out = [vals[n].score(f(vals[n])) for n in VAL_OBJ]
    print(f'{name:45s} {np.mean([o[0] for o in out]):.3f}  lion {out[0][0]:.3f} dipl {out[1][0]:.3f}', flush=True)
mean0, enc0, dec0 = light_weighted_basis(X, Wt, Wtr, 255, lam)
P = (X - mean0) @ enc0[:, :16]
cent = kmeans(P[::4], C, iters=30)
assign = torch.cdist(P, cent).argmin(1)
models = []
for it in range(3):
    models = []
    for c in range(C):
        sel = assign == c
        m, e, dd = light_weighted_basis(X[sel], Wt[sel], Wtr, 255, lam)
        S = (X[sel] - m) @ e
        idx = torch.multinomial(Wt[sel], 20000, replacement=True, generator=torch.Generator().manual_seed(1))
        bits, books = allocate(S[idx], 512 - 8, None, max_bits=8)
        models.append((m, e, dd, books))
    # reassign by metric reconstruction error with float coefficients truncated to kept dims
    errs = []
    for (m, e, dd, books) in models:
        keep = torch.tensor([len(b) > 1 for b in books])
        err = []
        for xb in torch.split(X, 8192):
            c = (xb - m) @ e
            cq = quant_books(c, books)
            err.append(((c - cq) ** 2).sum(1) + 0)  # coding error in metric space (orthonormal in metric)
        errs.append(torch.cat(err))
    # metric residual beyond kept dims is ignored (approx)
    new = torch.stack(errs, 1).argmin(1)
    print('iter', it, 'changed', (new != assign).float().mean().item(), 'sizes', [int((new == c).sum()) for c in range(C)], flush=True)
    assign = new
def pred(v):
    errs = []
    for (m, e, dd, books) in models:
        c = (v.T - m) @ e; errs.append(((c - quant_books(c, books)) ** 2).sum(1))
    a = torch.stack(errs, 1).argmin(1)
    y = torch.zeros(v.W.shape[0], v.T.shape[0], 3)
    for ci, (m, e, dd, books) in enumerate(models):
        idx = (a == ci).nonzero().squeeze(1)
        if len(idx) == 0: continue
        vv = type('o', (), {})(); vv.T = v.T[idx]; vv.W = v.W
        y[:, idx] = predict(vv, m, e, dd, lambda c: quant_books(c, books))
    return y
rep(f'clustered LW C={C} lam {lam}', pred)
