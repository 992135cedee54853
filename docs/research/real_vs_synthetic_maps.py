from lw import *
X = train_set(TRAIN_SEL)
raw = [0, 8, 16, 24]
vals = {n: (Val(n + '64', R + 'val.envs', maps=raw, cov=n), Val(n + '64', R + 'val.envs', cov=n)) for n in VAL_OBJ}
Wtr, _ = lights(R + 'trainsel.envs')
Wt = area_weights(TRAIN_SEL)
def rep(name, f):
    out = []
    for n in VAL_OBJ:
        for v in vals[n]:
            out.append(v.score(f(v)))
    raw_mean = np.mean([out[0][0], out[2][0]]); aug_mean = np.mean([out[1][0], out[3][0]])
    print(f'{name:45s} raw maps: {raw_mean:.3f} per map lion {["%.2f" % x for x in out[0][2]]} dipl {["%.2f" % x for x in out[2][2]]} | augmented: {aug_mean:.3f}', flush=True)
mean, B = pca_fit(X, 64)
rep('PCA-64 int8', lambda v: pca_predict(v.T, v.W, mean, B, True))
for lam in [0.1, 1.0, 10.0]:
    mean2, enc, dec = light_weighted_basis(X, Wt, Wtr, 255, lam)
    S = ((X - mean2) @ enc)[torch.multinomial(Wt, 20000, replacement=True, generator=torch.Generator().manual_seed(1))]
    bits, books = allocate(S, 512, None, max_bits=8)
    rep(f'LW lam {lam} coded k={int((bits>0).sum())}', lambda v: predict(v, mean2, enc, dec, lambda c: quant_books(c, books)))
    rep(f'LW lam {lam} float 64', lambda v: predict(v, mean2, enc[:, :64], dec[:, :64]))
