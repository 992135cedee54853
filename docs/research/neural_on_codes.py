"""A nonlinear decoder on top of the coded basis (one cluster): the record's codes
stand for Lloyd-Max levels of the first M light-weighted coefficients; a decoder
predicts all K coefficients from the decoded levels q, c_hat = W [q; act(A q + a)] + b,
starting at the linear coded model (W = [I 0]). Pretrained: basis, codebooks and
decoder fitted on the six training objects, tested on lion and diplodocus; own: all
three fitted on the object itself. Usage: neural_on_codes.py H [epochs]."""
import sys
from lw import *
import neural_decoder_lib as nd
H = int(sys.argv[1]); EPOCHS = int(sys.argv[2]) if len(sys.argv) > 2 else 30
K, LAM, M, BITS = nd.K, nd.LAM, 255, 512
torch.manual_seed(0)
Wtr, _ = lights(R + 'trainsel_nosun.envs')

def Decoder(h, S):
    return nd.Decoder(h, S, m=M)


def train(net, q, C, w, epochs):
    nd.train(net, q, C, w, epochs)

class CodedFit:
    def __init__(self, X, w):
        self.mean, self.enc, self.dec = light_weighted_basis(X, w, Wtr, K, LAM)
        self.C = (X - self.mean) @ self.enc
        self.S = self.C.std(0).clamp(min=1e-8)
        idx = torch.multinomial(w, 20000, replacement=True, generator=torch.Generator().manual_seed(1))
        self.bits, self.books = allocate(self.C[idx, :M], BITS, None, max_bits=8)
        self.w = w
    def codes(self, C):
        return quant_books(C[:, :M], self.books)
    def predict(self, v, net):
        c = (v.T - self.mean) @ self.enc
        with torch.no_grad():
            c_hat = net(self.codes(c))
        return nd.predict(v, self.mean, self.dec, c_hat)

vals = {n: Val(n + '64', R + 'valreal.envs', cov=n) for n in VAL_OBJ}
X = train_set(TRAIN_SEL); Wt = area_weights(TRAIN_SEL)
fit = CodedFit(X, Wt); del X
print(f'coded: {int((fit.bits > 0).sum())} directions get bits', flush=True)
q = fit.codes(fit.C)
lin = Decoder(0, fit.S)
res = [vals[n].score(fit.predict(vals[n], lin))[0] for n in VAL_OBJ]
print(f'pretrained coded (linear)          lion {res[0]:.3f} dipl {res[1]:.3f} mean {np.mean(res):.3f}', flush=True)
net = Decoder(H, fit.S)
t0 = time.time(); train(net, q, fit.C, Wt, EPOCHS); print(f'  {time.time() - t0:.0f} s')
res = [vals[n].score(fit.predict(vals[n], net))[0] for n in VAL_OBJ]
print(f'pretrained coded + decoder H {H}    lion {res[0]:.3f} dipl {res[1]:.3f} mean {np.mean(res):.3f}', flush=True)
for n in VAL_OBJ:
    v = vals[n]
    a = vertex_areas(n + '64'); a = a / a.mean()
    own = CodedFit(v.T, a)
    print(f'{n} own coded (linear) {v.score(own.predict(v, Decoder(0, own.S)))[0]:.3f}', flush=True)
    net = Decoder(H, own.S)
    train(net, own.codes(own.C), own.C, a, EPOCHS)
    print(f'{n} own coded + decoder H {H} {v.score(own.predict(v, net))[0]:.3f}', flush=True)
