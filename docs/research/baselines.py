from common import *
X = train_set(TRAIN_SEL); print('train', X.shape, flush=True)
vals = [Val(n + '64', R + 'val.envs', cov=n) for n in VAL_OBJ]
def report(name, preds):
    res = [v.score(p) for v, p in zip(vals, preds)]
    print(f'{name:40s} ' + '  '.join(f'{n}: {r[0]:.3f} (rel {r[1]:.4f})' for n, r in zip(VAL_OBJ, res)), flush=True)
for k in [32, 64]:
    mean, B = pca_fit(X, k)
    report(f'PCA-{k} f32 train', [pca_predict(v.T, v.W, mean, B, False) for v in vals])
    report(f'PCA-{k} int8 train', [pca_predict(v.T, v.W, mean, B, True) for v in vals])
preds = []
for v in vals:
    mean, B = pca_fit(v.T, 64); preds.append(pca_predict(v.T, v.W, mean, B, True))
report('PCA-64 int8 scene', preds)
# cosine split: T = C(n) - O; PCA on O (62 dims + normal in 2 bytes)
Ctr = torch.cat([cosine_transfer(normals(n)) for n in TRAIN_SEL])
O = Ctr - X
for k in [62]:
    mean, B = pca_fit(O, k)
    preds = []
    for v, n in zip(vals, VAL_OBJ):
        C = cosine_transfer(normals(n + '64'))
        yc = torch.einsum('vt,mct->mvc', C, v.W)
        preds.append(yc - pca_predict(C - v.T, v.W, mean, B, True))
    report(f'cos exact + PCA-{k} of occlusion, train', preds)
for C_, k in [(4, 63), (16, 63), (32, 63)]:
    means, bases, _ = cpca_fit(X[::2], C_, k)
    report(f'CPCA {C_}x{k} int8 train', [cpca_predict(v.T, v.W, means, bases) for v in vals])
