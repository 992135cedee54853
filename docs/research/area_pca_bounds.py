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
mean, B = wpca(X, Wt, 384)
for k in [64, 128, 168, 256, 384]:
    report(f'area PCA-{k} f32', [pred_coef(v, mean, B[:, :k], (v.T - mean) @ B[:, :k]) for v in vals])
