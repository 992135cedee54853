from common import *
X = train_set(TRAIN_SEL); print('train', X.shape, flush=True)
vals = [Val(n + '64', R + 'val.envs', cov=n) for n in VAL_OBJ]
Wtr, _ = lights(R + 'trainsel.envs')
report = reporter(vals)
Wt = area_weights(TRAIN_SEL)
def pred_books(v, mean, B, books):
    c = quant_books((v.T - mean) @ B, books)
    lb = torch.einsum('mct,tk->mck', v.W, B); lm = torch.einsum('mct,t->mc', v.W, mean)
    return torch.einsum('vk,mck->mvc', c, lb) + lm[:, None, :]
K = 200
for wname, w in [('unweighted', torch.ones(X.shape[0])), ('area', Wt)]:
    mean, B = wpca(X, w, K)
    ctr = (X - mean) @ B
    # weighted sampling for the allocation: resample rows by area weight
    idx = torch.multinomial(w, 40000, replacement=True)
    for lwname, lw in [('L2', None), ('light', light_moment(Wtr, B))]:
        bits, books = allocate(ctr[idx], 512, lw, max_bits=8)
        k = int((bits > 0).sum())
        print(wname, lwname, 'k', k, 'bits', bits[:k].tolist(), flush=True)
        report(f'{wname} PCA, Lloyd-Max greedy 512 bits ({lwname}) k={k}', [pred_books(v, mean, B, books) for v in vals])
