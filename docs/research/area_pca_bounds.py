from common import *
X = train_set(TRAIN_SEL); print('train', X.shape, flush=True)
vals = [Val(n + '64', R + 'val.envs', cov=n) for n in VAL_OBJ]
report = reporter(vals)
Wt = area_weights(TRAIN_SEL)
mean, B = wpca(X, Wt, 384)
for k in [64, 128, 168, 256, 384]:
    report(f'area PCA-{k} f32', [pred_coef(v, mean, B[:, :k], (v.T - mean) @ B[:, :k]) for v in vals])
