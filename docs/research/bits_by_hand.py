from common import *
X = train_set(TRAIN_SEL); print('train', X.shape, flush=True)
vals = [Val(n + '64', R + 'val.envs', cov=n) for n in VAL_OBJ]
def report(name, preds):
    res = [v.score(p) for v, p in zip(vals, preds)]
    print(f'{name:50s} ' + '  '.join(f'{n}: {r[0]:.3f} (rel {r[1]:.4f})' for n, r in zip(VAL_OBJ, res)), flush=True)
mean, B = pca_fit(X, 256)
for k in [64]:
    report(f'PCA-{k} int8', [pca_predict_bits(v.T, v.W, mean, B[:, :k], 8) for v in vals])
for bits, name in [([8]*32 + [4]*64, '32x8 + 64x4 (64 B)'), ([4]*128, '128x4'), ([6]*32+[4]*32+[3]*64, '32x6+32x4+64x3'),
                   ([5]*32+[4]*32+[3]*32+[2]*64, '32x5,32x4,32x3,64x2'), ([6]*16+[5]*32+[4]*32+[3]*48+[2]*32, 'mixed 160')]:
    k = len(bits); assert sum(bits) <= 512, sum(bits)
    for clip in [None, 4.0]:
        report(f'PCA-{k} {name} clip {clip}', [pca_predict_bits(v.T, v.W, mean, B[:, :k], torch.tensor(bits), clip) for v in vals])
report('PCA-128 f32 (512 B)', [pca_predict_bits(v.T, v.W, mean, B[:, :128], 16) for v in vals])
report('PCA-256 f32', [pca_predict_bits(v.T, v.W, mean, B[:, :256], 16) for v in vals])
