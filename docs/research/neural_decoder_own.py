"""The fine-tuned case: the basis and the nonlinear decoder fitted on the object itself
(its own 64-ray bake, the light metric of the training maps), against the same model
made linear (LW-64 int8 fitted on the object). Usage: neural_decoder_own.py H epochs."""
import sys, os
sys.argv = [sys.argv[0]] + sys.argv[1:]
H = int(sys.argv[1]); EPOCHS = int(sys.argv[2])
from lw import *
import neural_decoder_lib as nd
Wtr, _ = lights(R + 'trainsel_nosun.envs')
for n in VAL_OBJ:
    v = Val(n + '64', R + 'valreal.envs', cov=n)
    a = vertex_areas(n + '64'); a = a / a.mean()
    fit = nd.Fit(v.T, a, Wtr)
    lin = fit.decoder(0)
    print(f'{n}: LW-64 int8 own fit (linear) {v.score(fit.predict(v, lin, fit.C[:, :nd.D]))[0]:.3f}', flush=True)
    net = fit.decoder(H)
    t0 = time.time()
    fit.train(net, fit.C, EPOCHS, free=os.environ.get('FREE_LATENTS', '1') == '1')
    print(f'{n}: H {H} own fit, {EPOCHS} epochs ({time.time() - t0:.0f} s): {v.score(fit.predict(v, net, fit.z))[0]:.3f}', flush=True)
