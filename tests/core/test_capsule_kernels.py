"""Capsule narrow-phase kernels (core/contact/_capsule.pxd via _probe) against brute force.

Reference for the pair kernels (capsule-capsule, -sphere, -tablet): the signed depth is
    min over unit n of  f(n) = h_A(n) + h_B(-n) - n.(x_B - x_A)
with the support functions written here independently of the kernels: capsule
h(n) = n.x + l |n.a| + r, sphere n.x + r, tablet = the largest n.p over its candidate
support points (rim points r_rim u +- (L1/2) a, band point R1 n, cap points -+Z a + R2 n,
each kept only where it lies on its piece), checked against the kernels' own
tablet_support.  f is minimised over a 20k-point Fibonacci grid and over the great
circles n.a = 0 where a capsule's support has its kink (plus +-a x b for two capsules and
a tablet's +-axis, a flat face's kink), then by shrinking local re-sampling around the
best direction; the normal is the minimiser.
Reference for the walls: the largest penetration over a sampled capsule surface
(segment samples x ball directions), refined locally the same way.

Tolerances: |depth - ref| <= 0.01 max(|ref|, 0.01 r)  (1 % relative, 1e-4 r absolute for
small depths) and normal within 0.5 deg.  Poses lie near touching: targets from
-0.1 r (gap) to +0.05 r (overlap).
"""
import math

import numpy as np
import pytest

from pancoat.core.contact import _probe as P

MM = 1e-3
F = P.FEATURES
CAPSULE = P.capsule_shape(4.0 * MM, 10.0 * MM)          # r = 2 mm, l = 3 mm
TABLETS = {"420mg": (3.3, 5.1, 10.5), "flat": (3.2, 3.2, 8.0), "lens": (0.0, 3.0, 8.0)}
DEPTH_REL = 0.01
ANGLE_DEG = 0.5


# ------------------------------------------------------------------ helpers
def fib(n):
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], -1)


GRID = fib(20000)
CAP = fib(400)
CAP = CAP[CAP[:, 2] > 0.0]          # a hemisphere of offsets, flattened to a disc below


def rand_quat(rng, M):
    q = rng.normal(size=(M, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def axis_of(q):
    return P.quat_to_matrix(q)[:, [2, 5, 8]]


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def local_dirs(n, rad):
    """(M, K, 3) unit directions within about rad of each n (M, 3), n itself included."""
    e = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    u = unit(np.cross(n, e))
    v = np.cross(n, u)
    disc = CAP[:, :2]                                   # points of the unit disc
    off = rad * (disc[None, :, :1] * u[:, None, :] + disc[None, :, 1:] * v[:, None, :])
    return np.concatenate([n[:, None, :], unit(n[:, None, :] + off)], 1)


def _circle_min(f, idx, c):
    """min of f over the great circle perpendicular to c (m,3): 3600 angles, then
    shrinking 1-D windows.  Returns (value (m,), direction (m,3))."""
    m = len(idx)
    e = np.where(np.abs(c[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    u = unit(np.cross(c, e))
    v = np.cross(c, u)

    def dirs(th):                                       # th (m, K)
        return np.cos(th)[..., None] * u[:, None, :] + np.sin(th)[..., None] * v[:, None, :]
    th = np.broadcast_to(np.linspace(0, 2 * math.pi, 3600, endpoint=False), (m, 3600))
    val = f(idx, dirs(th))
    k = np.argmin(val, 1)
    t0 = th[np.arange(m), k]
    w = 2 * math.pi / 3600
    for _ in range(25):
        th = t0[:, None] + w * np.linspace(-2, 2, 21)[None, :]
        val = f(idx, dirs(th))
        k = np.argmin(val, 1)
        t0 = th[np.arange(m), k]
        w *= 0.3
    return val[np.arange(m), k], dirs(t0[:, None])[:, 0]


def minimise_sphere(f, M, circles=(), points=(), chunk=40):
    """argmin over unit n of f(idx, N) (N (m,K,3) -> (m,K)).  Fibonacci grid, plus the
    minima on the great circles perpendicular to the given axes (M,3) (where a capsule's
    support l|n.a| has its kink, so the minimum often sits in that valley) and the given
    candidate directions (M,3); then shrinking local re-sampling around the best.
    Returns (value (M,), n (M,3))."""
    val = np.empty(M)
    best = np.empty((M, 3))
    for lo in range(0, M, chunk):
        idx = np.arange(lo, min(M, lo + chunk))
        m = len(idx)
        v = f(idx, np.broadcast_to(GRID, (m,) + GRID.shape))
        k = np.argmin(v, 1)
        bv = v[np.arange(m), k]
        n = GRID[k]
        cands = [_circle_min(f, idx, c[idx]) for c in circles]
        cands += [(f(idx, p[idx][:, None, :])[:, 0], p[idx]) for p in points]
        for cv, cn in cands:
            better = cv < bv
            bv = np.where(better, cv, bv)
            n = np.where(better[:, None], cn, n)
        rad = 0.06
        for _ in range(40):
            N = local_dirs(n, rad)
            v = f(idx, N)
            k = np.argmin(v, 1)
            n = N[np.arange(m), k]
            rad *= 0.7
        val[idx] = v[np.arange(m), k]
        best[idx] = n
    return val, best


def h_capsule(N, x, a, shape):
    """Capsule support (world) in directions N (m,K,3); x, a (m,3)."""
    return (np.einsum("mkj,mj->mk", N, x) + shape["half_segment"] * np.abs(np.einsum("mkj,mj->mk", N, a))
            + shape["radius"])


def h_tablet_rel(N, a, L):
    """Tablet support relative to its centre, directions N (..., 3), axis a (..., 3)
    broadcastable; L = (L1, L2, L3) in metres.  Candidate points valid on their piece."""
    L1, L2, L3 = L
    rr, he = L3 / 2, L1 / 2
    R1 = math.hypot(rr, he)
    c = np.sum(N * a, -1)
    m = np.sqrt(np.maximum(1.0 - c * c, 0.0))          # |n - c a|
    best = np.maximum(rr * m + he * c, rr * m - he * c)  # the two rim circles
    best = np.where(np.abs(R1 * c) <= he, np.maximum(best, R1 * np.ones_like(c)), best)
    if L2 > L1:
        h = (L2 - L1) / 2
        R2 = (rr * rr + h * h) / (2 * h)
        Z = R2 - L2 / 2
        # top cap point -Z a + R2 n (height R2 c - Z >= he), bottom +Z a + R2 n
        best = np.where(R2 * c - Z >= he, np.maximum(best, R2 - Z * c), best)
        best = np.where(R2 * c + Z <= -he, np.maximum(best, R2 + Z * c), best)
    return best


def ref_pair(hA, hB, xa, xb, circles=(), points=()):
    """Brute-force signed depth and normal of A, B given support functions
    hA(idx, N), hB(idx, N) relative to the centres xa, xb (see minimise_sphere)."""
    d = xb - xa

    def f(idx, N):
        return hA(idx, N) + hB(idx, -N) - np.einsum("mkj,mj->mk", N, d[idx])
    return minimise_sphere(f, len(xa), circles, points)


def place(H, u, target):
    """Separations s along u (M,3) so that the grid estimate of the signed depth of
    f(n) = H(n) - s n.u equals target: s = min over n with n.u > 0 of (H - target)/(n.u)."""
    c = GRID @ u.T                                    # (K, M)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(c > 1e-3, (H.T - target[None, :]) / c, np.inf)
    return s.min(0)


def angle_deg(n1, n2):
    return np.degrees(np.arccos(np.clip(np.sum(n1 * n2, -1), -1.0, 1.0)))


def check_depth_normal(res, depth, normal, r):
    tol = DEPTH_REL * np.maximum(np.abs(depth), 0.01 * r)
    err = np.abs(res["depth"] - depth)
    assert np.all(np.isfinite(res["depth"])) and np.all(np.isfinite(res["normal"]))
    assert np.all(err <= tol), (err / tol).max()
    ang = angle_deg(res["normal"], normal)
    assert ang.max() <= ANGLE_DEG, ang.max()
    assert np.array_equal(res["hit"], res["depth"] > 0)


def seg_dist(p, x, a, l):
    t = np.clip(np.sum((p - x) * a, -1), -l, l)
    return np.linalg.norm(p - x - t[:, None] * a, axis=-1)


# ------------------------------------------------------------------ pair kernels
def _pair_poses(seed, M, hA_rel, hB_rel, r):
    """Random orientations, random direction; separation from the grid estimate so the
    signed depth is near a target in [-0.1 r, 0.05 r]."""
    rng = np.random.default_rng(seed)
    qa, qb = rand_quat(rng, M), rand_quat(rng, M)
    u = unit(rng.normal(size=(M, 3)))
    target = rng.uniform(-0.1 * r, 0.05 * r, M)
    G = np.broadcast_to(GRID, (M,) + GRID.shape)
    H = hA_rel(qa, G) + hB_rel(qb, -G)
    s = place(H, u, target)
    xa = rng.normal(scale=5 * MM, size=(M, 3))
    return qa, qb, xa, xa + s[:, None] * u, target


def _cap_rel(shape, q):
    a = axis_of(q)
    return lambda N: shape["half_segment"] * np.abs(np.einsum("mkj,mj->mk", N, a)) + shape["radius"]


def test_capsule_capsule_random():
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    M = 300

    def rel(q, N):
        return _cap_rel(CAPSULE, q)(N)
    qa, qb, xa, xb, target = _pair_poses(11, M, rel, rel, r)
    aa, ab = axis_of(qa), axis_of(qb)
    hA = lambda idx, N: l * np.abs(np.einsum("mkj,mj->mk", N, aa[idx])) + r
    hB = lambda idx, N: l * np.abs(np.einsum("mkj,mj->mk", N, ab[idx])) + r
    axb = unit(np.cross(aa, ab))
    depth, normal = ref_pair(hA, hB, xa, xb, circles=(aa, ab), points=(axb, -axb))
    assert np.abs(depth - target).max() < 0.05 * r             # placement (grid estimate) worked
    res = P.capsule_capsule(CAPSULE, xa, qa, xb, qb)
    check_depth_normal(res, depth, normal, r)
    # the point lies midway between the two support planes, on A's contact side
    n = res["normal"]
    hAn = np.sum(n * xa, 1) + l * np.abs(np.sum(n * aa, 1)) + r
    assert np.abs(np.sum(n * res["point"], 1) - (hAn - 0.5 * res["depth"])).max() < 0.01 * r
    assert np.abs(seg_dist(res["point"], xa, aa, l) - (r - 0.5 * res["depth"])).max() < 0.01 * r
    assert np.all(res["feature_a"] == F["capsule"]) and np.all(res["feature_b"] == F["capsule"])
    assert np.all(res["pair_class"] == P.PAIRS["patch_patch"])
    assert np.all(res["radius_a"] == r) and np.all(res["radius_b"] == r)


@pytest.mark.parametrize("shape", [CAPSULE, P.capsule_shape(4.0 * MM, 4.0 * MM)],
                         ids=["capsule", "ball"])
def test_capsule_sphere_random(shape):
    r, l = shape["radius"], shape["half_segment"]
    rb = 1.5 * MM
    M = 300
    qa, qb, xa, xb, target = _pair_poses(
        12, M, lambda q, N: _cap_rel(shape, q)(N), lambda q, N: np.full(N.shape[:2], rb), r)
    aa = axis_of(qa)
    depth, normal = ref_pair(lambda idx, N: l * np.abs(np.einsum("mkj,mj->mk", N, aa[idx])) + r,
                             lambda idx, N: np.full(N.shape[:2], rb), xa, xb, circles=(aa,))
    res = P.capsule_sphere(shape, xa, qa, rb, xb)
    check_depth_normal(res, depth, normal, r)
    # the point: midway between the surfaces on the line of centres' nearest points
    assert np.abs(np.linalg.norm(res["point"] - xb, axis=1) - (rb - 0.5 * res["depth"])).max() < 1e-9
    assert np.all(res["feature_b"] == F["sphere"]) and np.all(res["radius_b"] == rb)


def test_tablet_oracle_matches_kernel_support():
    """The reference tablet support (candidate points) against the kernels' _tb_h."""
    rng = np.random.default_rng(5)
    for L in TABLETS.values():
        Lm = tuple(v * MM for v in L)
        sh = P.tablet_shape(*Lm)
        M = 2000
        q = rand_quat(rng, M)
        n = unit(rng.normal(size=(M, 3)))
        n[:20] = axis_of(q[:20]) * np.sign(rng.normal(size=(20, 1)))      # the faces
        p, _ = P.tablet_support(sh, np.zeros(3), q, n)
        np.testing.assert_allclose(np.sum(p * n, 1), h_tablet_rel(n, axis_of(q), Lm),
                                   atol=1e-12 * Lm[2])


@pytest.mark.parametrize("name", list(TABLETS))
def test_capsule_tablet_random(name):
    Lm = tuple(v * MM for v in TABLETS[name])
    ts = P.tablet_shape(*Lm)
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    M = 240
    qa, qb, xa, xb, target = _pair_poses(
        13 + len(name), M, lambda q, N: _cap_rel(CAPSULE, q)(N),
        lambda q, N: h_tablet_rel(N, axis_of(q)[:, None, :], Lm), r)
    aa, ab = axis_of(qa), axis_of(qb)
    depth, normal = ref_pair(
        lambda idx, N: l * np.abs(np.einsum("mkj,mj->mk", N, aa[idx])) + r,
        lambda idx, N: h_tablet_rel(N, ab[idx][:, None, :], Lm), xa, xb,
        circles=(aa,), points=(ab, -ab))     # + the tablet's axis: a flat face's kink
    res = P.capsule_tablet(CAPSULE, xa, qa, ts, xb, qb)
    check_depth_normal(res, depth, normal, r)
    n = res["normal"]
    hAn = np.sum(n * xa, 1) + l * np.abs(np.sum(n * aa, 1)) + r
    assert np.abs(np.sum(n * res["point"], 1) - (hAn - 0.5 * res["depth"])).max() < 0.01 * r
    assert np.abs(seg_dist(res["point"], xa, aa, l) - (r - 0.5 * res["depth"])).max() < 0.01 * r
    # feature: the tablet's support in -n carries it; radii and pair class follow
    _, fsup = P.tablet_support(ts, xb, qb, -n)
    rims = np.isin(res["feature_b"], (F["top_rim"], F["bottom_rim"]))
    agree = res["feature_b"] == fsup
    assert agree.mean() > 0.95          # they may differ only at a region boundary
    assert np.all(res["pair_class"] == np.where(rims, P.PAIRS["rim_patch"], P.PAIRS["patch_patch"]))
    assert np.all(res["feature_a"] == F["capsule"])
    feat_r = {F["band"]: ts["R1"], F["top_cap"]: ts["R2"] if not ts["flat"] else 1e300,
              F["bottom_cap"]: ts["R2"] if not ts["flat"] else 1e300,
              F["top_rim"]: 0.0, F["bottom_rim"]: 0.0}
    np.testing.assert_allclose(res["radius_b"], [feat_r[f] for f in res["feature_b"]])


# ------------------------------------------------------------------ walls
def wall_ref(g, x, a, shape, M, chunk=25):
    """max over the capsule surface of g(points (m,K,3), idx) -> (m,K): sampled segment
    x ball directions, then shrinking local re-sampling.  Returns (value, argmax point)."""
    r, l = shape["radius"], shape["half_segment"]
    U = fib(3000)
    T = np.linspace(-l, l, 41)
    val = np.empty(M)
    pts = np.empty((M, 3))
    for lo in range(0, M, chunk):
        idx = np.arange(lo, min(M, lo + chunk))
        m = len(idx)
        P_ = (x[idx, None, None, :] + T[None, :, None, None] * a[idx, None, None, :]
              + r * U[None, None, :, :]).reshape(m, -1, 3)
        v = g(P_, idx)
        k = np.argmin(-v, 1)
        t = T[k // len(U)]
        u = U[k % len(U)]
        dt, rad = 2 * l / 40, 0.08
        for _ in range(9):
            Tl = np.clip(t[:, None] + dt * np.linspace(-1, 1, 9)[None, :], -l, l)   # (m, 9)
            Ul = local_dirs(u, rad)                                                  # (m, K, 3)
            P_ = (x[idx, None, None, :] + Tl[:, :, None, None] * a[idx, None, None, :]
                  + r * Ul[:, None, :, :]).reshape(m, -1, 3)
            v = g(P_, idx)
            k = np.argmax(v, 1)
            t = Tl[np.arange(m), k // Ul.shape[1]]
            u = Ul[np.arange(m), k % Ul.shape[1]]
            dt *= 0.4
            rad *= 0.4
        val[idx] = v[np.arange(m), k]
        pts[idx] = P_[np.arange(m), k]
    return val, pts


def test_capsule_plane_random():
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    rng = np.random.default_rng(21)
    M = 200
    q = rand_quat(rng, M)
    a = axis_of(q)
    nw = unit(rng.normal(size=(M, 3)))
    p0 = rng.normal(scale=5 * MM, size=(M, 3))
    target = rng.uniform(-0.1 * r, 0.05 * r, M)
    # height of the centre from the sampled lowest extent: l |a.nw| + r - target
    x = p0 + rng.normal(scale=5 * MM, size=(M, 3))
    x -= np.sum((x - p0) * nw, 1)[:, None] * nw
    x += (l * np.abs(np.sum(a * nw, 1)) + r - target)[:, None] * nw
    depth, _ = wall_ref(lambda Pt, idx: -np.einsum("mkj,mj->mk", Pt - p0[idx, None, :], nw[idx]),
                        x, a, CAPSULE, M)
    res = P.capsule_plane(CAPSULE, x, q, p0, nw)
    check_depth_normal(res, depth, -nw, r)
    assert np.all(res["radius_b"] == 1e300) and np.all(res["feature_b"] == F["plane"])


def test_capsule_drum_random():
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    Rd = 50 * MM
    rng = np.random.default_rng(22)
    M = 200
    q = rand_quat(rng, M)
    a = axis_of(q)
    phi = rng.uniform(0, 2 * math.pi, M)
    target = rng.uniform(-0.1 * r, 0.05 * r, M)
    # centre radius by bisection so that the segment ends' largest distance from the
    # axis plus r is Rd + target (placement only; the reference below samples the surface)
    e = np.stack([np.cos(phi), np.zeros(M), np.sin(phi)], 1)
    ah = a * np.array([1.0, 0.0, 1.0])
    lo, hi = np.zeros(M), np.full(M, Rd)
    for _ in range(60):
        rho = 0.5 * (lo + hi)
        ext = np.maximum(np.linalg.norm(rho[:, None] * e + l * ah, axis=1),
                         np.linalg.norm(rho[:, None] * e - l * ah, axis=1))
        over = ext + r - Rd > target
        hi = np.where(over, rho, hi)
        lo = np.where(over, lo, rho)
    x = rho[:, None] * e + np.array([0.0, 1.0, 0.0]) * rng.uniform(-10, 10, (M, 1)) * MM
    depth, pts = wall_ref(lambda Pt, idx: np.hypot(Pt[..., 0], Pt[..., 2]) - Rd, x, a, CAPSULE, M)
    normal = unit(pts * np.array([1.0, 0.0, 1.0]))
    res = P.capsule_drum(CAPSULE, x, q, Rd)
    check_depth_normal(res, depth, normal, r)
    assert np.all(res["radius_b"] == -Rd) and np.all(res["feature_b"] == F["drum"])


# ------------------------------------------------------------------ special cases
def _q_axis(axis):
    """Quaternion turning body z onto the unit world axis."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    c = float(z @ axis)
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    v = np.cross(z, axis)
    q = np.array([1.0 + c, *v])
    return q / np.linalg.norm(q)


def test_parallel_side_by_side_point_at_overlap_middle():
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    qx = _q_axis([1, 0, 0])
    for shift, tilt in ((0.0, 0.0), (0.4 * l, 0.0), (-1.3 * l, 0.0), (0.7 * l, 1e-9)):
        qb = _q_axis([1, 0, tilt])
        res = P.capsule_capsule(CAPSULE, [0, 0, 0], qx, [shift, 0, 2 * r - 0.02 * r], qb)
        mid = 0.5 * (max(-l, shift - l) + min(l, shift + l))
        assert res["hit"][0]
        assert res["depth"][0] == pytest.approx(0.02 * r, rel=1e-6)
        np.testing.assert_allclose(res["normal"][0], [0, 0, 1], atol=1e-8)
        np.testing.assert_allclose(res["point"][0], [mid, 0, r - 0.01 * r], atol=1e-6 * l)
    # gap: depth = -gap exactly
    res = P.capsule_capsule(CAPSULE, [0, 0, 0], qx, [0.3 * l, 0, 2 * r + 0.3 * MM], qx)
    assert res["depth"][0] == pytest.approx(-0.3 * MM, rel=1e-9) and not res["hit"][0]
    # end to end along the axis: gap between the cap tips
    res = P.capsule_capsule(CAPSULE, [0, 0, 0], qx, [2 * l + 2 * r + 0.1 * MM, 0, 0], qx)
    assert res["depth"][0] == pytest.approx(-0.1 * MM, rel=1e-9)
    np.testing.assert_allclose(res["normal"][0], [1, 0, 0], atol=1e-12)


def test_coincident_and_crossing_axes_no_nan():
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    for ax in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 2, 3]):
        q = _q_axis(ax)
        res = P.capsule_capsule(CAPSULE, [1e-3, 2e-3, 0], q, [1e-3, 2e-3, 0], q)
        n = res["normal"][0]
        assert np.all(np.isfinite(n)) and np.all(np.isfinite(res["point"]))
        assert np.linalg.norm(n) == pytest.approx(1.0)
        assert abs(n @ (np.asarray(ax) / np.linalg.norm(ax))) < 1e-12
        assert res["depth"][0] == pytest.approx(2 * r)
        # deterministic
        res2 = P.capsule_capsule(CAPSULE, [1e-3, 2e-3, 0], q, [1e-3, 2e-3, 0], q)
        assert np.array_equal(res2["normal"], res["normal"])
    # crossing at the centres: normal along a x b
    res = P.capsule_capsule(CAPSULE, [0, 0, 0], _q_axis([1, 0, 0]), [0, 0, 0], _q_axis([0, 1, 0]))
    assert abs(abs(res["normal"][0][2]) - 1.0) < 1e-12 and res["depth"][0] == pytest.approx(2 * r)
    # sphere centre on the axis
    res = P.capsule_sphere(CAPSULE, [0, 0, 0], _q_axis([0, 0, 1]), 1 * MM, [0, 0, 0.5 * l])
    assert np.all(np.isfinite(res["normal"])) and res["normal"][0] @ [0, 0, 1] == pytest.approx(0.0)
    assert res["depth"][0] == pytest.approx(r + 1 * MM)
    # segment through a tablet: finite, unit normal, depth beyond r
    for L in TABLETS.values():
        ts = P.tablet_shape(*(v * MM for v in L))
        for ax in ([0, 0, 1], [1, 0, 0], [1, 1, 1]):
            for x in ([0, 0, 0], [1e-3, 0, 0.5e-3]):
                res = P.capsule_tablet(CAPSULE, x, _q_axis(ax), ts, [0, 0, 0], [1, 0, 0, 0])
                assert np.all(np.isfinite(res["normal"])) and np.all(np.isfinite(res["point"]))
                assert np.linalg.norm(res["normal"][0]) == pytest.approx(1.0)
                assert res["depth"][0] > r and np.isfinite(res["depth"][0])


def test_tablet_gap_closed_form():
    """A vertical capsule above the apex of a tablet: gap = z_tip - L2/2."""
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    for L in TABLETS.values():
        Lm = tuple(v * MM for v in L)
        ts = P.tablet_shape(*Lm)
        for gap in (0.2 * MM, -0.05 * MM):
            z = Lm[1] / 2 + gap + r + l
            res = P.capsule_tablet(CAPSULE, [0, 0, z], [1, 0, 0, 0], ts, [0, 0, 0], [1, 0, 0, 0])
            assert res["depth"][0] == pytest.approx(-gap, rel=1e-9)
            np.testing.assert_allclose(res["normal"][0], [0, 0, -1], atol=1e-9)
            assert res["feature_b"][0] == F["top_cap"]
        # beside the band, lying horizontally: gap to the band sphere
        z = 0.0
        res = P.capsule_tablet(CAPSULE, [ts["R1"] + r + 0.1 * MM, 0, 0], _q_axis([0, 1, 0]), ts,
                               [0, 0, 0], [1, 0, 0, 0])
        if Lm[0] > 0:
            assert res["depth"][0] == pytest.approx(-0.1 * MM, rel=1e-6)
            assert res["feature_b"][0] == F["band"]


def test_plane_line_contact_point():
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    nw = np.array([0.0, 0.0, 1.0])
    d = 0.03 * r
    x = np.array([1e-3, -2e-3, r - d])
    res = P.capsule_plane(CAPSULE, x, _q_axis([1, 0, 0]), [0, 0, 0], nw)
    assert res["depth"][0] == pytest.approx(d)
    np.testing.assert_allclose(res["point"][0], [x[0], x[1], -0.5 * d], atol=1e-12)
    # tilted, both ends in: the point moves toward the deeper end (restoring torque)
    ax = np.array([1.0, 0.0, 0.002])                 # +end higher
    res = P.capsule_plane(CAPSULE, x, _q_axis(ax), [0, 0, 0], nw)
    ax /= np.linalg.norm(ax)
    d0, d1 = r - (x[2] - l * ax[2]), r - (x[2] + l * ax[2])
    assert d0 > 0 and d1 > 0 and res["depth"][0] == pytest.approx(max(d0, d1))
    assert res["point"][0][0] < x[0]
    torque_y = np.cross(res["point"][0] - x, nw)[1]  # force +nw on the capsule
    assert torque_y > 0                              # about +y: lifts the deeper -end
    # one end in only: the point is at that end
    ax = np.array([1.0, 0.0, 0.05])
    res = P.capsule_plane(CAPSULE, x, _q_axis(ax), [0, 0, 0], nw)
    ax /= np.linalg.norm(ax)
    dd = r - (x[2] - l * ax[2])
    np.testing.assert_allclose(res["point"][0], x - l * ax - (r - dd / 2) * nw, atol=1e-12)
    # apart: -gap
    res = P.capsule_plane(CAPSULE, [0, 0, r + 1e-4], _q_axis([1, 0, 0]), [0, 0, 0], nw)
    assert res["depth"][0] == pytest.approx(-1e-4, rel=1e-9) and not res["hit"][0]


def test_drum_line_contact_point():
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    Rd = 50 * MM
    d = 0.02 * r
    x = np.array([0.0, 3e-3, -(Rd - r + d)])
    res = P.capsule_drum(CAPSULE, x, _q_axis([0, 1, 0]), Rd)
    assert res["depth"][0] == pytest.approx(d)
    np.testing.assert_allclose(res["normal"][0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(res["point"][0], [0, x[1], -(Rd + d / 2)], atol=1e-12)
    res = P.capsule_drum(CAPSULE, [0, 0, -(Rd - r - 1e-4)], _q_axis([0, 1, 0]), Rd)
    assert res["depth"][0] == pytest.approx(-1e-4, rel=1e-6) and not res["hit"][0]


def test_capsule_shape_fields():
    s = P.capsule_shape(4e-3, 10e-3)
    assert s == {"radius": 2e-3, "half_segment": 3e-3, "bounding_radius": 5e-3}
    with pytest.raises(ValueError):
        P.capsule_shape(4e-3, 3e-3)


def test_tablet_flat_face_line_contact_point():
    """A capsule lying on a flat face: the force at the middle, toward the deeper end
    when tilted (the SDF is constant along the flat stretch)."""
    r, l = CAPSULE["radius"], CAPSULE["half_segment"]
    L = tuple(v * MM for v in TABLETS["flat"])
    ts = P.tablet_shape(*L)
    d = 0.02 * r
    x = np.array([0.5 * MM, -0.3 * MM, L[1] / 2 + r - d])
    res = P.capsule_tablet(CAPSULE, x, _q_axis([1, 0, 0]), ts, [0, 0, 0], [1, 0, 0, 0])
    assert res["depth"][0] == pytest.approx(d, rel=1e-9) and res["feature_b"][0] == F["top_cap"]
    np.testing.assert_allclose(res["normal"][0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(res["point"][0], [x[0], x[1], L[1] / 2 - d / 2], atol=1e-12)
    ax = np.array([1.0, 0.0, 0.001])                 # +end higher: the -end is deeper
    res = P.capsule_tablet(CAPSULE, x, _q_axis(ax), ts, [0, 0, 0], [1, 0, 0, 0])
    assert res["depth"][0] == pytest.approx(d + l * ax[2] / np.linalg.norm(ax), rel=1e-9)
    assert x[0] - l < res["point"][0][0] < x[0]
