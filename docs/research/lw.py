from common import *
def light_weighted_basis(X, w, Wlights, K, lam=0.1):
    """Reduced-rank optimum for y = w.T over the training lights: returns mean, enc [T,K], dec [T,K]."""
    mean = (X * w[:, None]).sum(0) / w.sum()
    CT = torch.zeros(X.shape[1], X.shape[1], dtype=torch.float64)
    for xb, wb in zip(torch.split(X, 16384), torch.split(w, 16384)):
        xc = (xb - mean) * wb.sqrt()[:, None]
        CT += xc.T.double() @ xc.double()
    CT /= w.sum()
    Wf = Wlights.reshape(-1, Wlights.shape[-1]).double()
    M = Wf.T @ Wf / Wf.shape[0]
    M = M + lam * M.diagonal().mean() * torch.eye(M.shape[0], dtype=torch.float64)
    e, U = torch.linalg.eigh(M); Rh = U @ torch.diag(e.sqrt()) @ U.T; Rinv = U @ torch.diag(1 / e.sqrt()) @ U.T
    ev, V = torch.linalg.eigh(Rh @ CT @ Rh); V = V.flip(1)[:, :K]
    return mean, (Rh @ V).float(), (Rinv @ V).float()
def predict(v, mean, enc, dec, quant=None):
    c = (v.T - mean) @ enc
    if quant is not None: c = quant(c)
    lb = torch.einsum('mct,tk->mck', v.W, dec); lm = torch.einsum('mct,t->mc', v.W, mean)
    return torch.einsum('vk,mck->mvc', c, lb) + lm[:, None, :]
