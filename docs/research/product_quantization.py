from common import *
X = train_set(TRAIN_SEL); print('train', X.shape, flush=True)
vals = [Val(n + '64', R + 'val.envs', cov=n) for n in VAL_OBJ]
def report(name, preds):
    res = [v.score(p) for v, p in zip(vals, preds)]
    print(f'{name:55s} ' + '  '.join(f'{n}: {r[0]:.3f} (rel {r[1]:.4f})' for n, r in zip(VAL_OBJ, res)) + f'  mean {np.mean([r[0] for r in res]):.3f}', flush=True)
Wt = torch.cat([(lambda a: a / a.mean())(vertex_areas(n)) for n in TRAIN_SEL])
def wpca(X, w, k):
    mean = (X * w[:, None]).sum(0) / w.sum()
    Xc = (X - mean) * w.sqrt()[:, None]
    C = Xc.T.double() @ Xc.double() / w.sum()
    e, v = torch.linalg.eigh(C); return mean, v[:, -k:].flip(1).float()
def pred_coef(v, mean, B, c):
    lb = torch.einsum('mct,tk->mck', v.W, B); lm = torch.einsum('mct,t->mc', v.W, mean)
    return torch.einsum('vk,mck->mvc', c, lb) + lm[:, None, :]
K = 384
mean, B = wpca(X, Wt, K)
ctr = (X - mean) @ B
idx = torch.multinomial(Wt, 60000, replacement=True)
bits, books = allocate(ctr[idx[:20000]], 512, None, max_bits=8)
print('k used', int((bits > 0).sum()), flush=True)
#report('area PCA384, LM greedy', [pred_coef(v, mean, B, quant_books((v.T - mean) @ B, books)) for v in vals])
groups = groups_from_bits(bits)[:64]; kk = sum(len(g) for g in groups)
print('groups', len(groups), [len(g) for g in groups], flush=True)
t = time.time(); pq = pq_fit(ctr[idx], groups); print('pq fit', time.time() - t, flush=True)
report(f'area PCA, PQ {len(groups)} bytes k={kk}', [pred_coef(v, mean, B[:, :kk], pq_apply((v.T - mean) @ B[:, :kk], groups, pq)) for v in vals])
