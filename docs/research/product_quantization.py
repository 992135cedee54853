from common import *
X = train_set(TRAIN_SEL); print('train', X.shape, flush=True)
vals = [Val(n + '64', R + 'val.envs', cov=n) for n in VAL_OBJ]
report = reporter(vals)
Wt = area_weights(TRAIN_SEL)
K = 384
mean, B = wpca(X, Wt, K)
ctr = (X - mean) @ B
idx = torch.multinomial(Wt, 60000, replacement=True)
bits, books = allocate(ctr[idx[:20000]], 512, None, max_bits=8)
print('k used', int((bits > 0).sum()), flush=True)
groups = groups_from_bits(bits)[:64]; kk = sum(len(g) for g in groups)
print('groups', len(groups), [len(g) for g in groups], flush=True)
t = time.time(); pq = pq_fit(ctr[idx], groups); print('pq fit', time.time() - t, flush=True)
report(f'area PCA, PQ {len(groups)} bytes k={kk}', [pred_coef(v, mean, B[:, :kk], pq_apply((v.T - mean) @ B[:, :kk], groups, pq)) for v in vals])
