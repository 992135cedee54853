"""The nonlinear decoder of nbf's neural recipe as research code (trainer/src/train/
neural.rs is the shipped one): a light-weighted basis of K directions fitted to rows
with area weights under a light set, and a decoder c_hat = S (B u + b + C act(A u + a))
of M inputs, u = q / S[:M], that starts as the linear model (B = [I 0], C = 0)."""
from lw import *
K, D, LAM = 384, 64, 3.0


class Decoder(torch.nn.Module):
    """c_hat = S * (B u + b + C act(A u + a)), u = inputs / S[:m]: in units of each
    coefficient's spread, so that one learning rate suits every parameter."""
    def __init__(self, h, S, m=D):
        super().__init__()
        self.S, self.m = S, m
        self.B = torch.nn.Parameter(torch.eye(K, m))
        self.A = torch.nn.Parameter(torch.randn(h, m) * (2.0 / m) ** 0.5)
        self.a = torch.nn.Parameter(torch.zeros(h))
        self.C = torch.nn.Parameter(torch.zeros(K, h))
        self.b = torch.nn.Parameter(torch.zeros(K))

    def forward(self, z):
        u = z / self.S[:self.m]
        out = u @ self.B.T + self.b
        if self.C.shape[1]:
            out = out + torch.nn.functional.leaky_relu(u @ self.A.T + self.a, 0.01) @ self.C.T
        return out * self.S


def train(net, inputs, target, w, epochs, lr=1e-3, batch=2048, latents=None, metric=None):
    """Adam with a cosine schedule on the area-weighted error in the light metric
    (`metric`: a Cholesky factor, identity when None). `latents`: a parameter of
    normalized latents trained along, int8-rounded in the loop (straight through);
    else `inputs` are fixed."""
    groups = [{'params': list(net.parameters()), 'lr': lr}] + ([{'params': [latents], 'lr': lr}] if latents is not None else [])
    opt = torch.optim.Adam(groups)
    n = target.shape[0]; per = (n + batch - 1) // batch
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs * per, eta_min=lr * 0.02)
    for e in range(epochs):
        total = 0.0
        for idx in torch.split(torch.randperm(n), batch):
            opt.zero_grad()
            if latents is not None:
                z = latents * net.S[:net.m]
                q = quantize_cols(z.detach())
                x = z[idx] + (q[idx] - z[idx]).detach()
            else:
                x = inputs[idx]
            r = net(x) - target[idx]
            if metric is not None:
                r = r @ metric
            loss = (w[idx] * (r * r).sum(1)).sum() / w[idx].sum()
            loss.backward(); opt.step(); sched.step(); total += loss.item() * len(idx) / n
        if e % max(1, epochs // 5) == 0 or e == epochs - 1:
            print(f'  epoch {e}: loss {total:.4e}', flush=True)
    net.eval()


def predict(v, mean, dec, c_hat):
    """y of validation scene v from coefficients c_hat [V, K] of the basis (mean, dec)."""
    lb = torch.einsum('mct,tk->mck', v.W, dec); lm = torch.einsum('mct,t->mc', v.W, mean)
    return torch.einsum('vk,mck->mvc', c_hat, lb) + lm[:, None, :]


class Fit:
    """The basis of rows X (area weights `areas`) in the metric of `Wlights`, and the
    decoder on their first D coefficients, int8."""
    def __init__(self, X, areas, Wlights):
        self.mean, self.enc, self.dec = light_weighted_basis(X, areas, Wlights, K, LAM)
        self.C = (X - self.mean) @ self.enc
        self.S = self.C.std(0).clamp(min=1e-8)
        self.w = areas
        self.z = self.C[:, :D]

    def decoder(self, h):
        return Decoder(h, self.S)

    def train(self, net, target, epochs, free=True):
        u = torch.nn.Parameter(target[:, :D] / self.S[:D])
        if free:
            train(net, None, target, self.w, epochs, latents=u)
        else:
            train(net, quantize_cols(target[:, :D]), target, self.w, epochs)
        self.z = (u * self.S[:D]).detach()

    def predict(self, v, net, z):
        with torch.no_grad():
            c_hat = net(quantize_cols(z))
        return predict(v, self.mean, self.dec, c_hat)
