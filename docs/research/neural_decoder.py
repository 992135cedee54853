"""A nonlinear decoder on 64 int8 latents, against the same model made linear.

The transfer image is coded in the light metric (light-weighted coordinates c, K of
them: |c - c_hat|^2 is the expected squared error of y over the training lights).
The decoder is c_hat(z) = B z + C act(A z + a) + b: linear when C = 0. Latents z are
free per vertex (an auto-decoder): fitted with the decoder on the training objects,
fitted alone (decoder frozen) on the held-out objects, int8 rounding in the loop
(straight-through). Usage: neural_decoder.py H [epochs] [val_steps]."""
from lw import *
import sys
import neural_decoder_lib as nd

H = int(sys.argv[1]) if len(sys.argv) > 1 else 256
EPOCHS = int(sys.argv[2]) if len(sys.argv) > 2 else 40
VAL_STEPS = int(sys.argv[3]) if len(sys.argv) > 3 else 300
import os
K, D, LAM = nd.K, nd.D, nd.LAM
LOSS_RIDGE = float(os.environ.get('LOSS_RIDGE', LAM))
# 0: training latents stay the projection (the decoder alone learns)
FREE_LATENTS = os.environ.get('FREE_LATENTS', '1') == '1'
torch.manual_seed(0)
X = train_set(TRAIN_SEL)
Wt = area_weights(TRAIN_SEL)
Wtr, _ = lights(R + 'trainsel_nosun.envs')
vals = {n: Val(n + '64', R + 'valreal.envs', cov=n) for n in VAL_OBJ}
mean, enc, dec = light_weighted_basis(X, Wt, Wtr, K, LAM)
Ctr = (X - mean) @ enc
# The loss metric on the coefficients: dec^T (M + LOSS_RIDGE m I) dec (identity when
# LOSS_RIDGE == LAM: the coefficients are orthonormal in the fitted metric).
Wf = Wtr.reshape(-1, Wtr.shape[-1]).double()
M = Wf.T @ Wf / Wf.shape[0]
M = M + LOSS_RIDGE * M.diagonal().mean() * torch.eye(M.shape[0], dtype=torch.float64)
G = dec.double().T @ M @ dec.double()
LG = torch.linalg.cholesky(G).float()  # r^T G r = |r LG|^2
del Wf, M
del X
print(f'train rows {Ctr.shape[0]}, K {K}, H {H}', flush=True)

S = Ctr.std(0).clamp(min=1e-8)  # every coefficient's spread: units of the fit

def Decoder(h):
    return nd.Decoder(h, S)

def fake_int8_rows(u, idx):
    """nbf's per-dimension int8 over the whole set (as export quantizes), straight through."""
    z = u * S[:D]
    q = quantize_cols(z.detach())
    return z[idx] + (q[idx] - z[idx]).detach()

def fit_latents(net, target, steps, lr=1e-3, train_decoder=False, weights=None, desc='', batch=2048):
    u = torch.nn.Parameter(target[:, :D] / S[:D], requires_grad=FREE_LATENTS or not train_decoder)
    groups = [{'params': [u], 'lr': lr}] if u.requires_grad else []
    if train_decoder:
        groups.append({'params': list(net.parameters()), 'lr': lr})
    opt = torch.optim.Adam(groups)
    n = target.shape[0]
    w = torch.ones(n) if weights is None else weights
    per_epoch = (n + batch - 1) // batch if train_decoder else 1
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps * per_epoch, eta_min=lr * 0.02)
    for s in range(steps):
        perm = torch.randperm(n) if train_decoder else torch.arange(n)
        total = 0.0
        for idx in torch.split(perm, batch if train_decoder else n):
            opt.zero_grad()
            r = net(fake_int8_rows(u, idx)) - target[idx]
            r = r @ LG
            loss = (w[idx] * (r * r).sum(1)).sum() / w[idx].sum()
            loss.backward(); opt.step(); sched.step(); total += loss.item() * len(idx) / n
        if s % max(1, steps // 6) == 0 or s == steps - 1:
            print(f'  {desc} step {s}: loss {total:.4e}', flush=True)
    return (u * S[:D]).detach()

def predict(v, c_hat):
    return nd.predict(v, mean, dec, c_hat)

def report(name, net, refit_steps):
    out = []
    for n in VAL_OBJ:
        v = vals[n]
        c = (v.T - mean) @ enc
        z = c[:, :D]
        if refit_steps:
            z = fit_latents(net, c, refit_steps, lr=3e-3, desc=f'{n} latents')
        with torch.no_grad():
            base = net(quantize_cols(z))
        out.append(v.score(predict(v, base)))
    print(f'{name:50s} {np.mean([o[0] for o in out]):.3f}  lion {out[0][0]:.3f} dipl {out[1][0]:.3f}  rel {np.mean([o[1] for o in out]):.4f}', flush=True)

linear = Decoder(0)
report('LW-64 int8, projection (linear)', linear, 0)
report('LW-64 int8, latents fitted (linear)', linear, VAL_STEPS)
net = Decoder(H)
t0 = time.time()
fit_latents(net, Ctr, EPOCHS, train_decoder=True, weights=Wt, desc='train')
print(f'trained in {time.time() - t0:.0f} s', flush=True)
net.eval()
for p in net.parameters(): p.requires_grad_(False)
report(f'H {H}: projection latents', net, 0)
report(f'H {H}: latents fitted, decoder frozen', net, VAL_STEPS)
torch.save(net.state_dict(), R + f'neural_decoder_H{H}.pt')
