from common import *
import sys
a = sys.argv[1]; b = sys.argv[2]
v = Val(a, R + 'test.envs', cov='dragon')
Tb = transfer(b)[0]
yb = torch.einsum('vt,mct->mvc', Tb, v.W)
r = v.score(yb)
print(f'{a} vs {b}: mean 8-bit RMSE {r[0]:.3f} rel {r[1]:.4f} per map', ['%.3f' % x for x in r[2]])
