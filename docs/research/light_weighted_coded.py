from lw import *
import sys
suf = sys.argv[1]; lam = float(sys.argv[2])
X = train_set([n + suf for n in TRAIN_SEL]); print('train', X.shape, suf, lam, flush=True)
vals = [Val(n + '64', R + 'val.envs', cov=n) for n in VAL_OBJ]
Wtr, _ = lights(R + 'trainsel.envs')
report = reporter(vals)
Wt = area_weights(TRAIN_SEL)
mean, enc, dec = light_weighted_basis(X, Wt, Wtr, 384, lam)
ctr = (X - mean) @ enc
idx = torch.multinomial(Wt, 60000, replacement=True, generator=torch.Generator().manual_seed(1))
S = ctr[idx]
report('LW PCA-64 int8', [predict(v, mean, enc[:, :64], dec[:, :64], quantize_cols) for v in vals])
bits, books = allocate(S[:20000], 512, None, max_bits=8); k = int((bits > 0).sum()); print('LM k', k, bits[:k].tolist())
report(f'LW LM-greedy k={k}', [predict(v, mean, enc, dec, lambda c: quant_books(c, books)) for v in vals])
gs = groups_from_bits(bits, 8)[:64]; kk = sum(map(len, gs)); print([len(g) for g in gs])
pq = [kmeans(S[:, g], 256, iters=20) for g in gs]
report(f'LW PQ 64x8 k={kk}', [predict(v, mean, enc[:, :kk], dec[:, :kk], lambda c: pq_apply(c, gs, pq)) for v in vals])
