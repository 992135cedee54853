"""Research helpers: read nbf data files, coverage dumps, and score like nbf eval."""
import json, struct, numpy as np

DT = {1: np.float32, 2: np.float16, 3: np.uint32}

def load(path):
    b = np.memmap(path, dtype=np.uint8, mode='r')
    count, mlen = struct.unpack_from('<II', b, 28)
    arrays = {}
    for i in range(count):
        e = bytes(b[64 + 64 * i: 128 + 64 * i])
        name = e[:32].rstrip(b'\0').decode()
        dtype, = struct.unpack_from('<I', e, 32)
        rows, cols, off = struct.unpack_from('<QQQ', e, 40)
        dt = np.dtype(DT[dtype])
        arrays[name] = np.ndarray((rows, cols), dtype=dt, buffer=b, offset=off)
    meta_off = 64 + 64 * count
    meta = json.loads(bytes(b[meta_off:meta_off + mlen]).decode())
    return arrays, meta

def solid_angles(n):
    # exact solid angles of the octahedral texels: numeric, by fine subsampling
    import functools
    return _solid(n)

_cache = {}
def _solid(n, sub=16):
    if n in _cache: return _cache[n]
    # direction of octahedral point (u,v) in [-1,1]^2, same convention as runtime (checked by sum)
    s = (np.arange(n * sub) + 0.5) / (n * sub) * 2 - 1
    u, v = np.meshgrid(s, s)  # v rows (j), u cols (i)
    d = octa_dir(u, v)
    # jacobian numerically via area of small quads: use formula dw = dA / |p|^3 for octahedron |x|+|y|+|z|=1
    x, y, z = octa_point(u, v)
    r = np.sqrt(x * x + y * y + z * z)
    # area element on the octahedron per unit (u,v) area: the octahedron face projected... use generic jacobian
    h = 2.0 / (n * sub)
    dwt = np.zeros((n * sub, n * sub))
    # finite differences of the unit directions
    eps = 1e-4
    du = octa_dir(u + eps, v) - octa_dir(u - eps, v)
    dv = octa_dir(u, v + eps) - octa_dir(u, v - eps)
    cr = np.cross(du, dv, axis=0)
    dwt = np.linalg.norm(cr, axis=0) / (4 * eps * eps) * h * h
    out = dwt.reshape(n, sub, n, sub).sum(axis=(1, 3)).reshape(-1)
    _cache[n] = out
    return out

def octa_point(u, v):
    x, z = u.copy(), v.copy()
    y = 1 - np.abs(u) - np.abs(v)
    neg = y < 0
    xo = np.where(neg, (1 - np.abs(z)) * np.sign(x), x)
    zo = np.where(neg, (1 - np.abs(x)) * np.sign(z), z)
    return xo, y, zo

def octa_dir(u, v):
    x, y, z = octa_point(u, v)
    r = np.sqrt(x * x + y * y + z * z)
    return np.stack([x / r, y / r, z / r])

def load_cov(path):
    b = np.fromfile(path, dtype=np.uint8)
    w, h = struct.unpack_from('<II', b, 0)
    rec = np.frombuffer(b[8:].tobytes(), dtype=np.dtype([('v', '<u4', 3), ('w', '<f4', 3)]))
    return w, h, rec['v'], rec['w']

class Scorer:
    """8-bit RMSE exactly as nbf eval: pixels = barycentric mix of vertex radiance,
    exposure from the reference's 99th percentile luminance, sRGB, 8 bits."""
    def __init__(self, cov_path):
        w, h, v, wt = load_cov(cov_path)
        self.mask = v[:, 0] != 0xFFFFFFFF
        self.v = v[self.mask].astype(np.int64)
        self.w = wt[self.mask].astype(np.float32)
    def pixels(self, rad):  # rad [V,3]
        return (rad[self.v] * self.w[:, :, None]).sum(axis=1)
    def tone(self, px, exposure):
        x = np.clip(px * exposure, 0, 1)
        s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
        return np.floor(s * 255 + 0.5)
    def exposure(self, ref_px):
        l = 0.2126 * ref_px[:, 0] + 0.7152 * ref_px[:, 1] + 0.0722 * ref_px[:, 2]
        k = min(int(len(l) * 0.99), len(l) - 1)
        p = np.partition(l, k)[k]
        return 1 / p if p > 0 else 1.0
    def rmse(self, rad, ref):
        rp = self.pixels(ref); e = self.exposure(rp)
        a = self.tone(self.pixels(rad), e); b = self.tone(rp, e)
        return float(np.sqrt(np.mean((a - b) ** 2)))
