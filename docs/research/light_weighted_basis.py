from common import *
X = train_set(TRAIN_SEL); print('train', X.shape, flush=True)
vals = [Val(n + '64', R + 'val.envs', cov=n) for n in VAL_OBJ]
Wtr, _ = lights(R + 'trainsel.envs'); Wf = Wtr.reshape(-1, Wtr.shape[-1]).double()
report = reporter(vals)
Wt = area_weights(TRAIN_SEL)
mean = (X * Wt[:, None]).sum(0) / Wt.sum()
Xc = (X - mean) * Wt.sqrt()[:, None]
CT = Xc.T.double() @ Xc.double() / Wt.sum()
M = Wf.T @ Wf / Wf.shape[0]
for lam in [1e-3, 1e-2, 1e-1, 1.0]:
    Mr = M + lam * M.diagonal().mean() * torch.eye(1024, dtype=torch.float64)
    e, U = torch.linalg.eigh(Mr); Rh = U @ torch.diag(e.sqrt()) @ U.T; Rinv = U @ torch.diag(1 / e.sqrt()) @ U.T
    ev, V = torch.linalg.eigh(Rh @ CT @ Rh); V = V.flip(1)
    for k in [64, 168]:
        Vk = V[:, :k]
        enc = (Rh @ Vk).float()     # coefficient c = Vk^T R (T - mean)
        dec = (Rinv @ Vk).float()   # T_hat = mean + R^-1 Vk c ; y = w . T_hat
        preds = []
        for v in vals:
            c = (v.T - mean) @ enc
            lb = torch.einsum('mct,tk->mck', v.W, dec); lm = torch.einsum('mct,t->mc', v.W, mean)
            preds.append(torch.einsum('vk,mck->mvc', c, lb) + lm[:, None, :])
        report(f'light-weighted PCA-{k} f32 lam {lam}', preds)
