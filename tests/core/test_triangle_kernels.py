"""Mesh-triangle kernels (core/contact/_triangle.pxd via _probe) against brute force.

The kernels' contract: the contact is the deepest point of the closed triangle inside
the particle.  FACE when the particle's support point in -n_side projects into the
triangle (depth = the support depth, as for a plane wall); otherwise the minimum of the
particle's signed distance sdf over the three edge segments (EDGE, or VERTEX at a
segment end), normal = the particle's outward normal at its surface point nearest to
that minimiser.

References written here, sharing no code with the kernels:
- the tablet's signed distance in numpy from its definition, the intersection of three
  balls (band R1 about the centre, caps R2 about -+Z on the axis; a flat tablet: the
  band ball and the slab |z| <= L1/2): inside, minus the least distance to a ball's
  sphere; outside, the least distance to the candidate points that lie in the solid
  (each ball's radial projection, checked for membership in all three, and the rim
  circles' nearest points).  It is checked against the distance to a densely sampled
  meridian profile and against membership in the balls;
- the support point: the candidate points c_i + R_i n, rim points, kept if in the solid;
- the edge minimum: 257 samples per edge, then golden-section search between the best
  sample's neighbours (sdf is convex along a line) to 1e-13 of the edge; its normal is
  the gradient, by central differences, of the edge's least sdf with respect to moving
  the edge (the nearest surface point's normal where sdf is smooth there; also defined
  where the minimiser is a kink of sdf, equidistant from two balls, as when an edge cuts
  into a rim);
- the deepest point of the whole triangle (barycentric grid, then a shrinking pattern
  search), to check the face/edge split: a sphere's contact equals it; for a tablet the
  face's support depth is >= it and an edge's minimum <= it (equal where the touching
  feature is smooth and the overlap shallow).

Poses: random planes at a random support depth 1e-6 .. 3e-2 of the particle's diameter,
random triangles of 0.03 to 30 times the diameter placed with an interior point, an
edge point or a vertex near the support point's foot (so faces, edges and vertices all
occur, overlapping and apart); both vertex orders (the triangles are two-sided).
"""
import math

import numpy as np
import pytest

from pancoat.core.contact import _probe as P

MM = 1e-3
F = P.FEATURES
T = P.TRIANGLE_PARTS
# (L1, L2, L3) mm: resources/scenes/default.toml's tablet, and a flat-faced one
TABLETS = {"default": (3.2, 5.1, 8.0), "flat": (3.2, 3.2, 8.0)}
SPHERE_R = 4.0 * MM
DEPTH_REL = 0.01
ANGLE_DEG = 0.5
TIE = 1e-9           # tie band, relative to the particle's size


# ------------------------------------------------------------------ helpers
def unit(v):
    if v.shape[-1] != 3:
        return v / np.sqrt(np.sum(v * v, -1, keepdims=True))
    return v / np.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2 + v[..., 2] ** 2)[..., None]


def rand_quat(rng, M):
    return unit(rng.normal(size=(M, 4)))


def rot(q):
    """(M,4) quaternions (w,x,y,z) -> (M,3,3) body->world matrices, written out here."""
    w, x, y, z = unit(np.asarray(q, float)).T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(unit(a) * unit(b), -1), -1.0, 1.0)))


def dot(a, b):
    """a.b over the last axis (written out: np.sum over an axis of three is slow)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def norm(a):
    return np.sqrt(dot(a, a))


class Tablet:
    """The solid and its pieces from L = (L1, L2, L3) [m], in the body frame."""

    def __init__(self, L):
        L1, L2, L3 = L
        self.L = L
        self.r, self.he = L3 / 2, L1 / 2
        self.R1 = math.hypot(self.r, self.he)
        self.flat = L2 <= L1
        self.size = L3
        if not self.flat:
            h = (L2 - L1) / 2
            self.R2 = (self.r ** 2 + h * h) / (2 * h)
            self.Z = self.R2 - L2 / 2
        self.shape = P.tablet_shape(*L)

    def contains(self, y, tol=1e-12):
        """y (..., 3) in the solid (to tol of its size)."""
        s = self.size * tol
        rho2 = y[..., 0] ** 2 + y[..., 1] ** 2
        ok = rho2 + y[..., 2] ** 2 <= (self.R1 + s) ** 2
        if self.flat:
            return ok & (np.abs(y[..., 2]) <= self.he + s)
        for zc in (-self.Z, self.Z):
            ok &= rho2 + (y[..., 2] - zc) ** 2 <= (self.R2 + s) ** 2
        return ok

    def sdf(self, q):
        """Signed distance of body points q (..., 3), nearest surface points, and the
        piece they lie on (FEATURES numbering)."""
        ez = np.array([0.0, 0.0, 1.0])
        rho = np.hypot(q[..., 0], q[..., 1])
        safe = np.where(rho > 0, rho, 1.0)
        u = np.stack([np.where(rho > 0, q[..., 0] / safe, 1.0), q[..., 1] / safe, 0 * rho], -1)
        if self.flat:
            balls = [(F["band"], 0.0, self.R1)]
            flatq = q * np.array([1.0, 1.0, 0.0])
            inner = [(F["top_cap"], self.he - q[..., 2], flatq + self.he * ez),
                     (F["bottom_cap"], self.he + q[..., 2], flatq - self.he * ez)]
        else:
            balls = [(F["top_cap"], -self.Z, self.R2), (F["band"], 0.0, self.R1),
                     (F["bottom_cap"], self.Z, self.R2)]
            inner = []
        for f, zc, R in balls:
            w = q - zc * ez
            lw = norm(w)
            y = zc * ez + (R / np.where(lw > 0, lw, 1))[..., None] * w
            inner.append((f, R - lw, y))
        # inside: the least distance to a ball's sphere (or a face plane)
        din = np.stack([d for _, d, _ in inner])
        k = np.argmin(din, 0)
        d_in = np.take_along_axis(din, k[None], 0)[0]
        # outside: the nearest candidate point that lies in the solid
        cands = [(f, y) for f, _, y in inner]
        cands += [(F["top_rim"], self.r * u + self.he * ez), (F["bottom_rim"], self.r * u - self.he * ez)]
        dist = np.stack([np.where(self.contains(y), norm(q - y), np.inf) for _, y in cands])
        j = np.argmin(dist, 0)
        d_out = np.take_along_axis(dist, j[None], 0)[0]
        ins = self.contains(q, tol=0.0)
        jj = np.where(ins, k, j)
        ys = np.stack([y for _, y in cands])
        y = np.take_along_axis(ys, jj[None, ..., None], 0)[0]
        f = np.array([f for f, _ in cands])[jj]
        return np.where(ins, -d_in, d_out), y, f

    def piece_of_normal(self, n):
        """The piece whose normal cone holds the body direction n (..., 3): a cap within
        beta of the axis, the band within alpha of the equator, a rim between."""
        c = n[..., 2]
        sin_alpha = self.he / self.R1
        cos_beta = 1 - 1e-9 if self.flat else math.sqrt(1 - (self.r / self.R2) ** 2)
        return np.where(c >= cos_beta, F["top_cap"], np.where(
            c <= -cos_beta, F["bottom_cap"], np.where(np.abs(c) <= sin_alpha, F["band"], np.where(
                c > 0, F["top_rim"], F["bottom_rim"]))))

    def support(self, n):
        """Support point (body) in body directions n (..., 3) and its piece."""
        ez = np.array([0.0, 0.0, 1.0])
        rho = np.hypot(n[..., 0], n[..., 1])
        u = np.where((rho > 0)[..., None], (n * [1, 1, 0]) / np.where(rho > 0, rho, 1)[..., None],
                     np.array([1.0, 0, 0]))
        if self.flat:
            cands = [(F["top_cap"], np.broadcast_to(self.he * ez, n.shape)),
                     (F["bottom_cap"], np.broadcast_to(-self.he * ez, n.shape))]
        else:
            cands = [(F["top_cap"], -self.Z * ez + self.R2 * n), (F["bottom_cap"], self.Z * ez + self.R2 * n)]
        cands += [(F["band"], self.R1 * n), (F["top_rim"], self.r * u + self.he * ez),
                  (F["bottom_rim"], self.r * u - self.he * ez)]
        val = np.stack([np.where(self.contains(y, 1e-9), dot(n, y), -np.inf) for _, y in cands])
        if self.flat:       # a face is the support only facing n exactly
            val[:2] = np.where(np.abs(n[..., 2]) == 1.0, val[:2] + 1e-300, -np.inf)
        j = np.argmax(val, 0)
        return np.choose(j[..., None], [y for _, y in cands]), np.choose(j, [f for f, _ in cands])


class Ball:
    def __init__(self, r):
        self.r = r
        self.size = 2 * r

    def sdf(self, q):
        lq = norm(q)
        return lq - self.r, self.r * q / lq[..., None], np.full(lq.shape, F["sphere"])

    def support(self, n):
        return self.r * n, np.full(n.shape[:-1], F["sphere"])


def world_sdf(body, x, R, pts):
    """sdf of world points pts (m, K, 3) for particles at x (m,3), R (m,3,3)."""
    qb = np.einsum("mji,mkj->mki", R, pts - x[:, None, :])
    d, sb, f = body.sdf(qb)
    return d, x[:, None, :] + np.einsum("mij,mkj->mki", R, sb), f


# ------------------------------------------------------------------ poses
def make_poses(rng, body, M, oriented=True):
    """Random particle poses and triangles near contact (see the module docstring)."""
    D = body.size
    q = rand_quat(rng, M) if oriented else np.tile([1.0, 0, 0, 0], (M, 1))
    R = rot(q)
    x = rng.normal(scale=5 * MM, size=(M, 3))
    m = unit(rng.normal(size=(M, 3)))                      # n_side
    dpl = D * 10 ** rng.uniform(-6, math.log10(3e-2), M)   # support depth of the plane
    pb, _ = body.support(np.einsum("mji,mj->mi", R, -m))
    p = x + np.einsum("mij,mj->mi", R, pb)
    o = p + dpl[:, None] * m                               # the foot of p on the plane
    e1 = unit(np.cross(m, np.where(np.abs(m[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])))
    e2 = np.cross(m, e1)
    L = D * 10 ** rng.uniform(-1.5, 1.5, M)
    th = rng.uniform(0, 2 * math.pi, M)[:, None] + np.array([0, 2, 4]) * math.pi / 3 \
        + rng.uniform(-0.6, 0.6, (M, 3))
    rad = L[:, None] * rng.uniform(0.3, 1.0, (M, 3))
    V = np.stack([rad * np.cos(th), rad * np.sin(th)], -1)            # (M, 3, 2)
    kind = rng.integers(0, 3, M)
    bary = rng.dirichlet([1, 1, 1], M)
    k0 = rng.integers(0, 3, M)
    t = rng.uniform(0, 1, M)
    ie = np.arange(M)
    edge_pt = (1 - t)[:, None] * V[ie, k0] + t[:, None] * V[ie, (k0 + 1) % 3]
    anchor = np.where((kind == 0)[:, None], np.einsum("mk,mkj->mj", bary, V),
                      np.where((kind == 1)[:, None], edge_pt, V[ie, k0]))
    ell = np.sqrt(2 * 0.5 * D * dpl) + 1e-3 * L * (kind == 0)
    phi = rng.uniform(0, 2 * math.pi, M)
    off = (rng.uniform(0, 1.5, M) * ell)[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    V = V - anchor[:, None, :] + off[:, None, :]
    tri = o[:, None, :] + V[..., :1] * e1[:, None, :] + V[..., 1:] * e2[:, None, :]
    flip = rng.random(M) < 0.5
    tri[flip] = tri[flip][:, ::-1]
    return x, q, R, tri


# ------------------------------------------------------------------ references
def golden_min(f, lo, hi, iters=60):
    """Vectorised golden-section minimisation of the convex f(t (m, e)) on [lo, hi],
    the ends included as candidates (a minimiser at a vertex)."""
    g = (math.sqrt(5) - 1) / 2
    a, b = lo.copy(), hi.copy()
    for _ in range(iters):
        c = b - g * (b - a)
        d = a + g * (b - a)
        left = f(c) <= f(d)
        b = np.where(left, d, b)
        a = np.where(left, a, c)
    cand = np.stack([0.5 * (a + b), lo, hi])
    val = np.stack([f(0.5 * (a + b)), f(lo), f(hi)])
    k = np.argmin(val, 0)
    return np.take_along_axis(cand, k[None], 0)[0], np.take_along_axis(val, k[None], 0)[0]


def ref_edges(body, x, R, tri, chunk=200):
    """Least sdf over the three edges: (value, t, edge index, point q*)."""
    M = len(x)
    out_v = np.empty(M); out_t = np.empty(M); out_k = np.empty(M, int); out_q = np.empty((M, 3))
    S = 257
    ts = np.linspace(0, 1, S)
    for lo in range(0, M, chunk):
        s = slice(lo, min(M, lo + chunk))
        a = tri[s]                                   # (m, 3, 3)
        b = np.roll(a, -1, axis=1)
        m = len(a)
        xs, Rs = x[s], R[s]

        def f_at(t):                                 # t (m, 3) -> (m, 3)
            pts = a + t[..., None] * (b - a)
            return world_sdf(body, xs, Rs, pts)[0]

        pts = a[:, :, None, :] + ts[None, None, :, None] * (b - a)[:, :, None, :]
        v = world_sdf(body, xs, Rs, pts.reshape(m, -1, 3))[0].reshape(m, 3, S)
        j = np.argmin(v, 2)
        t_lo = ts[np.maximum(j - 1, 0)]
        t_hi = ts[np.minimum(j + 1, S - 1)]
        t, val = golden_min(f_at, t_lo, t_hi)
        k = np.argmin(val, 1)
        ii = np.arange(m)
        out_v[s] = val[ii, k]
        out_t[s] = t[ii, k]
        out_k[s] = k
        out_q[s] = a[ii, k] + t[ii, k, None] * (b[ii, k] - a[ii, k])
    return out_v, out_t, out_k, out_q


def _into_triangle(y, a, b, c):
    """The point of the triangle a b c (m,3 each) nearest to y (m, K, 3) in its plane."""
    n = np.cross(b - a, c - a)
    n = unit(n)[:, None, :]
    y = y - dot(y - a[:, None], n)[..., None] * n
    best = y
    out = np.zeros(y.shape[:-1], bool)
    dmin = np.full(y.shape[:-1], np.inf)
    for e0, e1 in ((a, b), (b, c), (c, a)):
        e0 = e0[:, None]; e1 = e1[:, None]
        side = dot(np.cross(e1 - e0, y - e0), n) < 0
        out |= side
        t = np.clip(dot(y - e0, e1 - e0) / dot(e1 - e0, e1 - e0), 0, 1)
        z = e0 + t[..., None] * (e1 - e0)
        d = norm(y - z)
        closer = side & (d < dmin)
        dmin = np.where(closer, d, dmin)
        best = np.where(closer[..., None], z, best)
    return np.where(out[..., None], best, y)


def ref_triangle_min(body, x, R, tri, seeds, scales, chunk=100, n=24, rounds=80):
    """Least sdf over the whole closed triangle: a barycentric grid and the given seed
    points (m, S, 3) with their initial steps (m, S), each polished by a shrinking
    pattern search in the triangle's plane (points kept in the triangle)."""
    M = len(x)
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    G = np.stack([i[keep], j[keep]], -1) / n                    # (K, 2) barycentric u, v
    pat = np.stack(np.meshgrid(np.linspace(-1, 1, 3), np.linspace(-1, 1, 3)), -1).reshape(-1, 2)
    out = np.empty(M)
    for lo in range(0, M, chunk):
        s = slice(lo, min(M, lo + chunk))
        a, b, c = tri[s, 0], tri[s, 1], tri[s, 2]
        xs, Rs = x[s], R[s]
        m = len(a)
        ii = np.arange(m)
        e1 = unit(b - a)
        e2 = unit(np.cross(np.cross(b - a, c - a), e1))
        pts = a[:, None] + G[None, :, :1] * (b - a)[:, None] + G[None, :, 1:] * (c - a)[:, None]
        v = world_sdf(body, xs, Rs, pts)[0]
        k = np.argmin(v, 1)
        starts = np.concatenate([pts[ii, k][:, None], seeds[s]], 1)             # (m, S+1, 3)
        steps = np.concatenate([np.linalg.norm(b - a, axis=-1)[:, None] / n, scales[s]], 1)
        starts = _into_triangle(starts, a, b, c)
        best = world_sdf(body, xs, Rs, starts)[0]
        cur = starts
        for it in range(rounds):
            # the pattern turned by the golden angle each round: it cannot stall in a
            # narrow valley of sdf (the kink above a rim) that runs between its directions
            ph = 2.39996 * it
            pr = pat @ np.array([[math.cos(ph), math.sin(ph)], [-math.sin(ph), math.cos(ph)]])
            off = (pr[None, None, :, :1] * e1[:, None, None, :]
                   + pr[None, None, :, 1:] * e2[:, None, None, :])
            trial = cur[:, :, None, :] + steps[..., None, None] * off                  # (m, S+1, P, 3)
            sh = trial.shape
            trial = _into_triangle(trial.reshape(m, -1, 3), a, b, c)
            val = world_sdf(body, xs, Rs, trial)[0].reshape(sh[:-1])
            kk = np.argmin(val, 2)
            vb = np.take_along_axis(val, kk[..., None], 2)[..., 0]
            pb = np.take_along_axis(trial.reshape(sh), kk[..., None, None], 2)[:, :, 0]
            better = vb < best
            best = np.where(better, vb, best)
            cur = np.where(better[..., None], pb, cur)
            steps = np.where(better, steps, 0.7 * steps)
        out[s] = best.min(1)
    return out


def inside_tri(tri, p, nrm):
    """Numpy barycentric test of p's projection (signed areas of the sub-triangles)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area = dot(np.cross(b - a, c - a), nrm)
    l0 = dot(np.cross(c - b, p - b), nrm) / area
    l1 = dot(np.cross(a - c, p - c), nrm) / area
    l2 = 1 - l0 - l1
    lam = np.stack([l0, l1, l2], -1)
    # distance of the projection to the nearest edge line, for the tie band
    edges = [(b, c), (c, a), (a, b)]
    dl = np.stack([np.abs(dot(np.cross(e1 - e0, p - e0), nrm)) / np.linalg.norm(e1 - e0, axis=-1)
                   for e0, e1 in edges], -1)
    return np.all(lam >= 0, -1), dl.min(-1)


def ref_edge_normal(body, x, R, tri, k, t, v):
    """The gradient of the edge's least sdf m(w) = min_t sdf(q(t) + w) with respect to
    moving the edge by w, by central differences (golden section near the unperturbed
    minimiser t): the normal of an edge or vertex contact, also where the minimiser is a
    kink of sdf (equidistant from two balls)."""
    M = len(x)
    ii = np.arange(M)
    a = tri[ii, k]
    b = tri[ii, (k + 1) % 3]
    h = 1e-4 * np.maximum(np.abs(v), 1e-6 * body.size)
    grad = np.zeros((M, 3))
    lo = np.clip(t - 0.01, 0, 1)[:, None]
    hi = np.clip(t + 0.01, 0, 1)[:, None]
    for j in range(3):
        vals = []
        for sgn in (1.0, -1.0):
            sh = sgn * h[:, None] * np.eye(3)[j]

            def f_at(tt):
                pts = a[:, None, :] + tt[..., None] * (b - a)[:, None, :] + sh[:, None, :]
                return world_sdf(body, x, R, pts)[0]
            vals.append(golden_min(f_at, lo, hi, iters=80)[1][:, 0])
        grad[:, j] = (vals[0] - vals[1]) / (2 * h)
    return unit(grad)


def reference(body, x, R, tri):
    """Semantic reference: face (support depth) or the edges' sdf minimum."""
    nrm = unit(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    sg = np.where(dot(x - tri[:, 0], nrm) >= 0, 1.0, -1.0)
    ns = sg[:, None] * nrm
    pb, fs = body.support(np.einsum("mji,mj->mi", R, -ns))
    p = x + np.einsum("mij,mj->mi", R, pb)
    face, dl = inside_tri(tri, p, nrm)
    d_face = -dot(p - tri[:, 0], ns)
    v, t, k, qs = ref_edges(body, x, R, tri)
    _, s, fe = world_sdf(body, x, R, qs[:, None, :])
    s, fe = s[:, 0], fe[:, 0]
    n_edge = np.where((v < 0)[:, None], unit(s - qs), unit(qs - s))
    if isinstance(body, Tablet):
        n_edge[~face] = ref_edge_normal(body, x[~face], R[~face], tri[~face], k[~face], t[~face],
                                        v[~face])
        # the edge contact's feature: the piece whose normals hold it (a kink between
        # the band and a cap is a rim's)
        fe = body.piece_of_normal(np.einsum("mji,mj->mi", R, n_edge))
    vert = (t <= 1e-9) | (t >= 1 - 1e-9)
    where = np.where(face, T["face"], np.where(vert, T["vert0"] + np.where(t >= 0.5, (k + 1) % 3, k),
                                                T["edge0"] + k))
    return dict(face=face, tie=dl <= TIE * body.size, depth=np.where(face, d_face, -v),
                normal=np.where(face[:, None], -ns, n_edge), feature=np.where(face, fs, fe),
                where=where, t=t, qstar=qs, foot=p + d_face[:, None] * ns)


def run_kernel(body, x, q, tri, apart):
    if isinstance(body, Ball):
        return P.sphere_triangle(body.r, x, tri[:, 0], tri[:, 1], tri[:, 2], apart=apart)
    return P.tablet_triangle(body.shape, x, q, tri[:, 0], tri[:, 1], tri[:, 2], apart=apart)


def part(where):
    """0 face, 1 edge, 2 vertex."""
    return np.where(where == T["face"], 0, np.where(where < T["vert0"], 1, 2))


def shapes():
    return {name: Tablet(tuple(v * MM for v in L)) for name, L in TABLETS.items()}


BODIES = dict(shapes(), sphere=Ball(SPHERE_R))


# ------------------------------------------------------------------ the references' own checks
def profile(body, K=20000):
    """Dense samples (rho, z) of the meridian profile of a Tablet."""
    r, he = body.r, body.he
    al = math.atan2(he, r)
    band = np.linspace(-al, al, K)
    pts = [np.stack([body.R1 * np.cos(band), body.R1 * np.sin(band)], -1)]
    if body.flat:
        rr = np.linspace(0, r, K)
        pts += [np.stack([rr, np.full(K, he)], -1), np.stack([rr, np.full(K, -he)], -1)]
    else:
        be = math.asin(r / body.R2)
        ph = np.linspace(0, be, K)
        pts += [np.stack([body.R2 * np.sin(ph), -body.Z + body.R2 * np.cos(ph)], -1),
                np.stack([body.R2 * np.sin(ph), body.Z - body.R2 * np.cos(ph)], -1)]
    return np.concatenate(pts)


@pytest.mark.parametrize("name", ["default", "flat", "lens"])
def test_reference_sdf_matches_sampled_profile(name):
    """The numpy sdf against the distance to a densely sampled meridian profile (a solid
    of revolution: the nearest surface point lies in the point's meridian half-plane),
    signed by membership in the balls."""
    L = {"lens": (0.0, 3.0, 8.0)}.get(name, TABLETS.get(name))
    body = Tablet(tuple(v * MM for v in L))
    rng = np.random.default_rng(3)
    M = 300
    q = rng.normal(size=(M, 3)) * body.R1 * rng.uniform(0.05, 1.3, (M, 1))
    q[:100] = unit(q[:100]) * body.R1 * rng.uniform(0.97, 1.03, (100, 1))     # near the surface
    brute = np.empty(M)
    d, y, _ = body.sdf(q)
    prof = profile(body)
    qm = np.stack([np.hypot(q[:, 0], q[:, 1]), q[:, 2]], -1)
    for lo in range(0, M, 50):
        dd = qm[lo:lo + 50, None, :] - prof[None]
        brute[lo:lo + 50] = np.sqrt(dd[..., 0] ** 2 + dd[..., 1] ** 2).min(1)
    brute = np.where(body.contains(q, 0.0), -brute, brute)
    spacing = 2 * body.R1 / 20000
    assert np.abs(d - brute).max() <= spacing
    # the nearest point is a surface point at |sdf| from q
    assert np.abs(norm(y - q) - np.abs(d)).max() <= 1e-12 * body.size
    assert np.abs(body.sdf(y)[0]).max() <= 1e-12 * body.size


@pytest.mark.parametrize("name", ["default", "flat", "lens"])
def test_kernel_sdf_matches_reference(name):
    L = {"lens": (0.0, 3.0, 8.0)}.get(name, TABLETS.get(name))
    body = Tablet(tuple(v * MM for v in L))
    rng = np.random.default_rng(4)
    M = 20000
    x = rng.normal(scale=5 * MM, size=(M, 3))
    q = rand_quat(rng, M)
    R = rot(q)
    b = rng.normal(size=(M, 3)) * body.R1 * rng.uniform(0.0, 1.5, (M, 1))
    b[:5000] = unit(b[:5000]) * body.R1 * rng.uniform(0.99, 1.01, (5000, 1))
    b[5000:6000] = b[5000:6000] * [1e-3, 1e-3, 1.0]                 # near the axis
    pts = x + np.einsum("mij,mj->mi", R, b)
    d_ref, s_ref, _ = world_sdf(body, x, R, pts[:, None, :])
    d, s = P.tablet_sdf(body.shape, x, q, pts)
    assert np.abs(d - d_ref[:, 0]).max() <= 1e-12 * body.size
    # nearest points: the same, but where two pieces are equally near (ambiguous)
    assert np.abs(norm(s - pts) - np.abs(d)).max() <= 1e-12 * body.size
    assert np.abs(body.sdf(np.einsum("mji,mj->mi", R, s - x))[0]).max() <= 1e-12 * body.size
    assert np.mean(norm(s - s_ref[:, 0]) <= 1e-9 * body.size) > 0.999


# ------------------------------------------------------------------ random triangles
N_POSES = 800
N_WHOLE = 200        # of which checked against the whole triangle's deepest point
MIN_COUNTS = {"face": 300, "edge": 200, "vertex": 80}


@pytest.mark.parametrize("name", list(BODIES))
def test_random_triangles_match_reference(name):
    body = BODIES[name]
    D = body.size
    tablet = isinstance(body, Tablet)
    rng = np.random.default_rng(sum(map(ord, name)) + 7)
    x, q, R, tri = make_poses(rng, body, N_POSES, oriented=tablet)
    ref = reference(body, x, R, tri)
    res = run_kernel(body, x, q, tri, apart=True)
    kp = part(res["where"])
    counts = {k: int(np.sum(kp == i)) for i, k in enumerate(("face", "edge", "vertex"))}
    for k, n in MIN_COUNTS.items():
        assert counts[k] >= n, counts
    # the face / edge / vertex split and the part touched, but for ties
    end = np.minimum(ref["t"], 1 - ref["t"])
    ties = ref["tie"] | (~ref["face"] & (end > 1e-9) & (end <= 1e-7))
    assert np.all((res["where"] == ref["where"]) | ties)
    assert ties.sum() <= 2
    # depth (= -gap when apart) and normal
    ok = np.abs(ref["depth"]) > TIE * D
    assert ok.mean() > 0.99
    rel = np.abs(res["depth"] - ref["depth"]) / np.abs(ref["depth"])
    assert rel[ok].max() <= DEPTH_REL, rel[ok].max()
    ang = angle_deg(res["normal"], ref["normal"])
    assert ang[ok].max() <= ANGLE_DEG, ang[ok].max()
    assert np.sum(ref["depth"][ok] > 0) > 0.6 * N_POSES and np.sum(ref["depth"][ok] < 0) > 0.05 * N_POSES
    # the point: midway between the triangle's point and the particle's surface point
    face = kp == 0
    q_star = np.where(face[:, None], ref["foot"], ref["qstar"])
    expect = q_star + 0.5 * res["depth"][:, None] * res["normal"]
    assert norm(res["point"] - expect)[ok].max() <= 1e-6 * D
    # features, radii, pair classes
    assert np.all(res["feature_b"] == F["triangle"])
    assert np.all(res["radius_b"] == np.where(face, 1e300, 0.0))
    if tablet:
        agree = res["feature_a"] == ref["feature"]
        assert agree[ok].mean() > 0.97
        rims = np.isin(res["feature_a"], (F["top_rim"], F["bottom_rim"]))
        assert np.all(res["pair_class"] == np.where(rims, P.PAIRS["rim_patch"], P.PAIRS["patch_patch"]))
        feat_r = np.array([1e300 if body.flat else body.R2, body.R1, 1e300 if body.flat else body.R2, 0, 0])
        np.testing.assert_allclose(res["radius_a"], feat_r[res["feature_a"]], rtol=1e-12)
    else:
        assert np.all(res["feature_a"] == F["sphere"]) and np.all(res["radius_a"] == body.r)
        assert np.all(res["pair_class"] == P.PAIRS["patch_patch"])
    # without `apart`: the same contacts where touching, rejected otherwise
    res0 = run_kernel(body, x, q, tri, apart=False)
    assert np.array_equal(res0["hit"], res["depth"] > 0)
    assert np.all(res0["hit"][ok] == (ref["depth"][ok] > 0))
    h = res0["hit"]
    for key in ("depth", "normal", "point", "radius_a", "radius_b", "feature_a", "where"):
        assert np.array_equal(res0[key][h], res[key][h]), key
    # (an upper bound of -gap: the plane's, or the edges' bounds; to rounding)
    assert np.all(res0["depth"][~h] <= 0)
    assert np.all(res0["depth"][~h] >= res["depth"][~h] - 1e-12 * D)
    # against the deepest point of the whole triangle (a subset): an edge's minimum is
    # <= it; the face's support depth is >= it and equal where the support point is on a
    # smooth piece (to the shallow-overlap term); a sphere's contact equals it
    s = slice(0, N_WHOLE)
    seeds = np.stack([ref["foot"][s], ref["qstar"][s], res["point"][s]], 1)
    scale = np.sqrt(D * np.maximum(np.abs(ref["depth"][s]), 1e-9 * D))[:, None] * np.ones((1, 3))
    whole = -ref_triangle_min(body, x[s], R[s], tri[s], seeds, scale)
    d, f, o = res["depth"][s], face[s], ok[s]
    rw = (d - whole) / np.abs(whole)
    assert np.all(rw[o & ~f] <= 1e-6) and np.all(rw[o & f] >= -1e-6)
    smooth = ~np.isin(res["feature_a"][s], (F["top_rim"], F["bottom_rim"]))
    assert np.abs(rw[o & smooth]).max() <= DEPTH_REL
    if tablet:
        # a rim on the face: the plane point above it is nearer the band or the cap, by
        # up to 1/cos(theta/2) for a wedge of normals theta wide (the band's and the
        # cap's normals at the rim), plus the curvature of the band at deep overlaps
        cap_n = math.pi / 2 if body.flat else math.acos(body.r / body.R2)
        theta = cap_n - math.atan2(body.he, body.r)
        assert rw[o & f & ~smooth].max() <= 1.25 * (1 / math.cos(theta / 2) - 1) + 0.01
    assert np.abs(rw[o & ~f]).max() <= DEPTH_REL
    if not tablet:
        assert np.abs(rw[o]).max() <= 1e-6
    print(f"\n{name}: counts {counts}, max depth error {rel[ok].max():.2e} (relative), max normal "
          f"error {ang[ok].max():.2e} deg, face support depth / whole-triangle depth - 1 up to "
          f"{rw[o & f].max():.3f} (rims), edges {np.abs(rw[o & ~f]).max():.1e}")


# ------------------------------------------------------------------ a face is a plane
@pytest.mark.parametrize("name", list(BODIES))
def test_face_equals_plane_kernel(name):
    """On a large triangle the face contact is tablet_plane's / sphere_plane's on the
    triangle's plane (through v0, normal n_side = -the contact normal), to the bit."""
    body = BODIES[name]
    D = body.size
    rng = np.random.default_rng(8)
    M = 2000
    tablet = isinstance(body, Tablet)
    q = rand_quat(rng, M) if tablet else np.tile([1.0, 0, 0, 0], (M, 1))
    R = rot(q)
    x = rng.normal(scale=5 * MM, size=(M, 3))
    m = unit(rng.normal(size=(M, 3)))
    pb, _ = body.support(np.einsum("mji,mj->mi", R, -m))
    o = x + np.einsum("mij,mj->mi", R, pb) + (D * 10 ** rng.uniform(-6, -1.5, M))[:, None] * m
    e1 = unit(np.cross(m, rng.normal(size=(M, 3))))
    e2 = np.cross(m, e1)
    big = 100 * D
    tri = o[:, None] + big * (np.array([1.0, -0.5, -0.5])[None, :, None] * e1[:, None]
                              + np.array([0.0, 0.9, -0.9])[None, :, None] * e2[:, None])
    tri[::2] = tri[::2, ::-1]
    res = run_kernel(body, x, q, tri, apart=True)
    assert np.all(res["where"] == T["face"]) and np.all(res["hit"])
    nw = -res["normal"]
    np.testing.assert_allclose(norm(nw - m), 0, atol=1e-12)
    if tablet:
        pl = P.tablet_plane(body.shape, x, q, tri[:, 0], nw)
    else:
        pl = P.sphere_plane(body.r, x, tri[:, 0], nw)
    for key in ("hit", "depth", "normal", "point", "radius_a", "radius_b", "feature_a", "pair_class"):
        assert np.array_equal(res[key], pl[key]), key
    assert np.all(pl["feature_b"] == F["plane"]) and np.all(res["feature_b"] == F["triangle"])


# ------------------------------------------------------------------ two coplanar triangles
def _slide(body, q, depth, offsets):
    """A particle touching the plane z = 0 at the given support depth, the foot of its
    support point at y = offset (x = 0.3 D), against A = (a, b, c) on y > 0 and
    B = (b, a, d) on y < 0, which share the edge a b on the x axis.  Returns the two
    kernels' contacts (dicts over the offsets)."""
    D = body.size
    L = 20 * D
    a, b, c, d = [-L, 0, 0], [L, 0, 0], [0, L, 0], [0, -L, 0]
    K = len(offsets)
    qq = np.tile(q, (K, 1))
    if isinstance(body, Tablet):
        p_rel, _ = P.tablet_support(body.shape, np.zeros(3), qq, [0.0, 0.0, -1.0])
    else:
        p_rel = np.tile([0.0, 0.0, -body.r], (K, 1))
    assert np.all(p_rel[:, 1] == 0.0)       # turned about y: the support point's y is the centre's
    x = np.stack([np.full(K, 0.3 * D), offsets, np.full(K, -depth)], 1) - p_rel
    A = run_kernel(body, x, qq, np.tile([a, b, c], (K, 1, 1)), apart=True)
    B = run_kernel(body, x, qq, np.tile([b, a, d], (K, 1, 1)), apart=True)
    return A, B, x


def _q_about_y(deg):
    t = math.radians(deg) / 2
    return np.array([math.cos(t), 0.0, math.sin(t), 0.0])


SLIDES = [("sphere", 0.0, "sphere"), ("default", 90.0, "band"), ("default", 10.0, "bottom_cap"),
          ("flat", 90.0, "band"), ("flat", 0.0, "bottom_cap")]


@pytest.mark.parametrize("name,tilt,feature", SLIDES, ids=[f"{n}-{f}" for n, _, f in SLIDES])
def test_shared_edge_continuity(name, tilt, feature):
    """Sliding across the shared edge: exactly on it both triangles report their face
    (the same contact); just off it, the neighbour's edge contact equals the owner's
    face contact (depth and normal continuous) when a smooth piece touches."""
    body = BODIES[name]
    D = body.size
    rel = np.array([1e-6, 1e-9, 1e-12])
    offsets = np.concatenate([-rel[::-1], [0.0], rel]) * D
    for depth in (1e-5 * D, 1e-2 * D):
        A, B, _ = _slide(body, _q_about_y(tilt), depth, offsets)
        assert np.all(A["feature_a"] == F[feature]) or feature == "sphere"
        on = offsets == 0
        assert A["where"][on] == T["face"] and B["where"][on] == T["face"]
        for key in ("depth", "normal", "point"):
            assert np.array_equal(A[key][on], B[key][on]), key
        assert A["depth"][on][0] == pytest.approx(depth, rel=1e-9)
        pos = offsets > 0
        assert np.all(A["where"][pos] == T["face"]) and np.all(B["where"][pos] == T["edge0"])
        assert np.all(B["where"][~pos & ~on] == T["face"]) and np.all(A["where"][~pos & ~on] == T["edge0"])
        face_d = np.where(pos, A["depth"], B["depth"])
        edge_d = np.where(pos, B["depth"], A["depth"])
        face_n = np.where(pos[:, None], A["normal"], B["normal"])
        edge_n = np.where(pos[:, None], B["normal"], A["normal"])
        assert np.abs(edge_d - face_d).max() <= 1e-6 * depth
        assert angle_deg(edge_n, face_n).max() <= 1e-3
        np.testing.assert_array_equal(face_d[~on], np.full(6, face_d[on][0]))


@pytest.mark.parametrize("name", list(TABLETS))
def test_shared_edge_rim_is_sharp(name):
    """A rim is a sharp edge: at the shared edge the owner's face contact keeps the
    support depth (tablet_plane's), the neighbour's edge contact the deepest point of
    the edge line, which is nearer the band or the cap than the rim: less deep (the
    normal, the kink's subgradient perpendicular to the edge, is the face's here).
    Checked against the numpy sdf."""
    body = BODIES[name]
    D = body.size
    depth = 1e-3 * D
    offsets = np.array([1e-9 * D])
    A, B, x = _slide(body, _q_about_y(45.0), depth, offsets)
    assert A["where"][0] == T["face"] and B["where"][0] == T["edge0"]
    assert A["feature_a"][0] == F["bottom_rim"] and B["feature_a"][0] == F["bottom_rim"]
    assert A["depth"][0] == pytest.approx(depth, rel=1e-9)
    L = 20 * D
    tri = np.array([[[L, 0, 0], [-L, 0, 0], [0, -L, 0]]])
    R = rot(_q_about_y(45.0)[None])
    v, t, k, qs = ref_edges(body, x, R, tri)
    assert k[0] == 0
    assert B["depth"][0] == pytest.approx(-v[0], rel=1e-6)
    n_ref = ref_edge_normal(body, x, R, tri, k, t, v)
    assert angle_deg(B["normal"], n_ref)[0] <= 0.01
    ratio = B["depth"][0] / A["depth"][0]
    assert 0.5 < ratio < 0.99, ratio
    print(f"\n{name}: rim at the shared edge, edge depth / face depth = {ratio:.4f}, normals "
          f"{angle_deg(A['normal'], B['normal'])[0]:.1f} deg apart")


# ------------------------------------------------------------------ a rim on a triangle edge
def _circle_line_distance(c, ax, r, p0, e, K=200000):
    """Distance from the circle (centre c, unit axis ax, radius r) to the line p0 + s e:
    dense angles, then local refinement; returns (distance, nearest circle point)."""
    u = unit(np.cross(ax, [1.0, 0.0, 0.0] if abs(ax[0]) < 0.9 else [0.0, 1.0, 0.0]))
    v = np.cross(ax, u)

    def dist(th):
        P_ = c + r * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v)
        w = P_ - p0
        w = w - (w @ e)[:, None] * e
        return norm(w), P_
    th = np.linspace(0, 2 * math.pi, K, endpoint=False)
    h = 2 * math.pi / K
    for _ in range(30):
        d, _ = dist(th)
        t0 = th[np.argmin(d)]
        th = t0 + h * np.linspace(-2, 2, 41)
        h *= 0.2
    d, P_ = dist(th)
    return d.min(), P_[np.argmin(d)]


@pytest.mark.parametrize("name", list(TABLETS))
@pytest.mark.parametrize("psi", [30.0, 90.0])
def test_rim_on_triangle_edge(name, psi):
    """An edge-on tablet (axis along x) whose top rim touches a triangle's edge v0 v1,
    the edge crossing the rim's tangent at psi, the triangle reaching away from the
    tablet along the rim's normal n_rim (so no face contact).  Apart: depth = -gap =
    -(the circle-line distance, by dense sampling of the circle), normal n_rim, the rim
    feature (sharp: radius 0, a rim-patch pair).  Overlapping: the edge cuts into the
    rim's wedge, against the numpy sdf."""
    body = BODIES[name]
    D = body.size
    q = _q_about_y(90.0)                          # body z -> world x
    ax = np.array([1.0, 0.0, 0.0])
    c = body.he * ax                              # the top rim's centre (tablet at 0)
    gam = math.radians(40.0)                      # between the band's and the cap's normals
    radial = np.array([0.0, math.cos(0.3), math.sin(0.3)])
    n_rim = math.cos(gam) * radial + math.sin(gam) * ax
    tan = np.cross(ax, radial)
    p_rim = c + body.r * radial
    e = math.cos(math.radians(psi)) * tan + math.sin(math.radians(psi)) * np.cross(n_rim, tan)
    gaps = np.array([1e-3, 1e-6, -1e-6, -1e-4, -1e-2]) * D
    M = len(gaps)
    p0 = p_rim + gaps[:, None] * n_rim
    v0 = p0 - 3 * D * e
    v1 = p0 + 2 * D * e
    v2 = p0 + 4 * D * n_rim
    tri = np.stack([v0, v1, v2], 1)
    x = np.zeros((M, 3))
    qq = np.tile(q, (M, 1))
    res = run_kernel(body, x, qq, tri, apart=True)
    assert np.all(res["where"] == T["edge0"])
    assert np.all(res["feature_a"] == F["top_rim"]) and np.all(res["radius_a"] == 0.0)
    assert np.all(res["pair_class"] == P.PAIRS["rim_patch"]) and np.all(res["radius_b"] == 0.0)
    apart = gaps > 0
    for i in np.where(apart)[0]:
        g, pc = _circle_line_distance(c, ax, body.r, p0[i], e)
        assert res["depth"][i] == pytest.approx(-g, rel=1e-6)
        assert angle_deg(res["normal"][i], n_rim) <= 1e-3
        assert norm(res["point"][i] - (pc + 0.5 * g * n_rim)) <= 1e-6 * D
    R = rot(qq)
    v, t, k, qs = ref_edges(body, x, R, tri)
    assert np.all(k == 0)
    np.testing.assert_allclose(res["depth"], -v, rtol=1e-6)
    n_ref = ref_edge_normal(body, x, R, tri, k, t, v)
    assert angle_deg(res["normal"], n_ref).max() <= 0.01
    assert np.array_equal(res["hit"], ~apart)
