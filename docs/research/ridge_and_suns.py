from lw import *
X = train_set(TRAIN_SEL)
vals = {n: Val(n + '64', R + 'valreal.envs', cov=n) for n in VAL_OBJ}
Wt = area_weights(TRAIN_SEL)
def rep(name, f):
    out = [vals[n].score(f(vals[n])) for n in VAL_OBJ]
    print(f'{name:45s} {np.mean([o[0] for o in out]):.3f}  lion {out[0][0]:.3f} dipl {out[1][0]:.3f}', flush=True)
mean, B = pca_fit(X, 64)
rep('PCA-64 int8', lambda v: pca_predict(v.T, v.W, mean, B, True))
means, bases, _ = cpca_fit(X[::2], 16, 63)
rep('CPCA-16 int8', lambda v: cpca_predict(v.T, v.W, means, bases))
for env in ['trainsel', 'trainsel_nosun']:
    Wtr, _ = lights(R + env + '.envs')
    for lam in [1.0, 3.0, 10.0, 30.0]:
        mean2, enc, dec = light_weighted_basis(X, Wt, Wtr, 255, lam)
        S = ((X - mean2) @ enc)[torch.multinomial(Wt, 20000, replacement=True, generator=torch.Generator().manual_seed(1))]
        bits, books = allocate(S, 512, None, max_bits=8)
        rep(f'{env} LW lam {lam} coded k={int((bits>0).sum())}', lambda v: predict(v, mean2, enc, dec, lambda c: quant_books(c, books)))
