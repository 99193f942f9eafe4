"""The spray's ray caster (core/_spray.pyx) and body-frame map (core/spray_bins.py).

References are independent of the kernel: first hits from a dense march plus bisection
on the shapes' signed distances, a numpy loop over all particles, projected areas of
the tablet's regions in closed form, wall points checked on the wall equations, and
surface points drawn by rejection from whole spheres.
"""
import math

import numpy as np
import pytest

from pancoat.core import _spray as sp
from pancoat.core.shapes import CapsuleGeometry, SphereGeometry, TabletGeometry
from pancoat.core.spray_bins import BinLayout, layout_for, surface_area

DEFAULT = TabletGeometry(3.2e-3, 5.1e-3, 8e-3)
FLAT = TabletGeometry(3.0e-3, 3.0e-3, 8e-3)
LENS = TabletGeometry(0.0, 1.0e-3, 10e-3)          # L1 = 0, R2 = 25 mm
DOMED = TabletGeometry(0.5e-3, 7.9e-3, 8e-3)       # near the convexity limit 2 R1
SPHERE = SphereGeometry(6e-3)
CAPSULE = CapsuleGeometry(4e-3, 11e-3)
#: grazing tolerance of the references [m]: rays whose closest approach to the surface,
#: or hit points whose distance to a feature edge, is below it are left out (counted)
GRAZE = 1e-9


# ---------------------------------------------------------------------------------
# independent geometry

def rotation(q):
    """(M,4) quaternions (w,x,y,z) -> (M,3,3) body->world matrices."""
    q = np.asarray(q, float).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def components(g, p):
    """Signed distances (..., m) whose max is the shape's (convex) distance bound, and
    the region each one's surface belongs to (None: region by z, the capsule)."""
    if g.name == "tablet":
        a = 0.5 * g.edge_thickness
        band = np.linalg.norm(p, axis=-1) - g.band_radius
        if g.is_flat:
            return np.stack([p[..., 2] - a, -p[..., 2] - a, band], -1), (0, 1, 2)
        Z, R2 = g.cap_offset, g.cap_radius
        up = np.linalg.norm(p + [0.0, 0.0, Z], axis=-1) - R2
        down = np.linalg.norm(p - [0.0, 0.0, Z], axis=-1) - R2
        return np.stack([up, down, band], -1), (0, 1, 2)
    if g.name == "sphere":
        return (np.linalg.norm(p, axis=-1) - g.radius)[..., None], (0,)
    l = g.half_segment
    zc = np.clip(p[..., 2], -l, l)
    seg = np.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2 + (p[..., 2] - zc) ** 2)
    return (seg - g.radius)[..., None], None


def sdf(g, p):
    return components(g, p)[0].max(-1)


def reference_hits(g, o, d, samples=256):
    """First hits of body-frame rays (o, unit d; origins outside) with shape g.

    Along a ray the distance bound is convex (a max of convex functions), so a dense
    march brackets its minimum, a ternary search finds it, and bisection from the
    bracket's start finds the entry.  Returns (status (M,) 1 hit / 0 miss / -1 graze,
    t (M,), point (M,3), region (M,) with -1 where a feature edge is within GRAZE)."""
    M = len(o)
    rb = 1.1 * g.bounding_radius
    tc = -(o * d).sum(1)                               # closest approach to the centre
    t = tc[:, None] + np.linspace(-rb, rb, samples)[None, :]
    f = sdf(g, o[:, None, :] + t[..., None] * d[:, None, :])
    i = np.argmin(f, 1)
    step = 2 * rb / (samples - 1)
    lo = tc - rb + np.maximum(i - 1, 0) * step
    hi = tc - rb + np.minimum(i + 1, samples - 1) * step
    F = lambda tt: sdf(g, o + tt[:, None] * d)
    for _ in range(90):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        left = F(m1) < F(m2)
        hi = np.where(left, m2, hi)
        lo = np.where(left, lo, m1)
    tmin = 0.5 * (lo + hi)
    fmin = F(tmin)
    status = np.where(fmin < -GRAZE, 1, np.where(fmin > GRAZE, 0, -1))
    a, b = tc - rb, tmin.copy()                        # f(a) > 0 >= f(b) on hits
    for _ in range(200):
        mid = 0.5 * (a + b)
        inside = F(mid) <= 0
        b = np.where(inside, mid, b)
        a = np.where(inside, a, mid)
        if np.all(b - a <= 1e-13):
            break
    th = b
    p = o + th[:, None] * d
    comp, regions = components(g, p)
    if regions is None:
        l = g.half_segment
        region = np.where(p[:, 2] > l, 0, np.where(p[:, 2] < -l, 1, 2))
        edge = np.minimum(np.abs(p[:, 2] - l), np.abs(p[:, 2] + l)) < GRAZE
    else:
        order = np.sort(comp, 1)
        region = np.asarray(regions)[np.argmax(comp, 1)]
        edge = order[:, -2] > -GRAZE if comp.shape[1] > 1 else np.zeros(M, bool)
    region = np.where(edge, -1, region)
    return status, th, p, region


def random_rays(rng, M, centre, rb, spread=1.3):
    """Rays from a shell 2.5-6 rb around ``centre`` towards a ball of ``spread`` rb."""
    u = unit(rng.normal(size=(M, 3)))
    o = centre + u * rb * rng.uniform(2.5, 6.0, (M, 1))
    aim = centre + unit(rng.normal(size=(M, 3))) * spread * rb * rng.uniform(0, 1, (M, 1)) ** (1 / 3)
    return o, unit(aim - o)


# ---------------------------------------------------------------------------------
# exact shapes against the reference

@pytest.mark.parametrize("geometry", [DEFAULT, FLAT, LENS, DOMED, SPHERE, CAPSULE],
                         ids=["default", "flat", "lens", "domed", "sphere", "capsule"])
def test_single_particle_hits_match_the_signed_distance_reference(geometry):
    rng = np.random.default_rng(23)
    shape = sp.kernel_shape(geometry)
    M = 1500
    x = rng.uniform(-0.05, 0.05, (M, 3))
    q = unit(rng.normal(size=(M, 4)))
    rb = geometry.bounding_radius
    o, d = random_rays(rng, M, x, rb)
    far = rng.random(M) < 0.2                      # a fifth from 0.3 m away
    o[far] = x[far] - 0.3 * d[far]
    R = rotation(q)
    ob = np.einsum("mji,mj->mi", R, o - x)         # R^T (o - x)
    db = np.einsum("mji,mj->mi", R, d)
    status, t_ref, p_ref, region_ref = reference_hits(geometry, ob, db)
    kernel = [sp.intersect_one(shape, x[m], q[m], o[m], d[m]) for m in range(M)]
    hit = np.array([k is not None for k in kernel])
    ok = status >= 0
    assert np.count_nonzero(~ok) < 0.01 * M                       # grazing rays left out
    assert 0.25 * M < np.count_nonzero(status == 1) < 0.9 * M     # both outcomes exercised
    np.testing.assert_array_equal(hit[ok], status[ok] == 1)
    both = np.flatnonzero(hit & (status == 1))
    t = np.array([kernel[m][0] for m in both])
    p = np.array([kernel[m][1] for m in both])
    region = np.array([kernel[m][2] for m in both])
    assert np.max(np.abs(t - t_ref[both])) < 1e-9
    assert np.max(np.linalg.norm(p - p_ref[both], axis=1)) < 1e-9
    sharp = region_ref[both] >= 0
    assert np.count_nonzero(~sharp) < 0.01 * len(both)
    np.testing.assert_array_equal(region[sharp], region_ref[both][sharp])
    if geometry.name != "sphere":
        assert len(np.unique(region)) == (2 if geometry is LENS else 3)   # every feature met


def test_origin_inside_a_particle_is_a_hit_at_zero():
    shape = sp.kernel_shape(DEFAULT)
    t, p, region = sp.intersect_one(shape, [0.01, 0, 0], [1, 0, 0, 0], [0.01, 0, 0.001], [0, 0, 1])
    assert t == 0.0 and np.allclose(p, [0, 0, 0.001]) and region in (0, 1, 2)
    assert sp.intersect_one(shape, [0, 0, 0], [1, 0, 0, 0], [0, 0, 0.01], [0, 0, 1]) is None  # behind


# ---------------------------------------------------------------------------------
# the grid walk against a loop over all particles

def numpy_tablet_hits(g, x, q, o, d):
    """First hit of every ray with every tablet: a plain loop over particles, each ray-ball
    chord from the textbook quadratic.  Returns (target, t, body point, region)."""
    K = len(o)
    best = np.full(K, np.inf)
    target = np.full(K, -4)
    point = np.full((K, 3), np.nan)
    region = np.full(K, -1)
    R = rotation(q)
    balls = [(np.array([0, 0, -g.cap_offset]), g.cap_radius, 0),
             (np.array([0, 0, g.cap_offset]), g.cap_radius, 1),
             (np.zeros(3), g.band_radius, 2)]
    for i in range(len(x)):
        ob = (o - x[i]) @ R[i]
        db = d @ R[i]
        entry = np.full(K, -np.inf)
        exit_ = np.full(K, np.inf)
        which = np.full(K, -1)
        for c, r, reg in balls:
            m = ob - c
            b = (m * db).sum(1)
            disc = b * b - ((m * m).sum(1) - r * r)
            s = np.sqrt(np.maximum(disc, 0))
            t0 = np.where(disc >= 0, -b - s, np.inf)
            t1 = np.where(disc >= 0, -b + s, -np.inf)
            which = np.where(t0 > entry, reg, which)
            entry = np.maximum(entry, t0)
            exit_ = np.minimum(exit_, t1)
        hit = (entry <= exit_) & (entry > 0) & (entry < best)
        best = np.where(hit, entry, best)
        target = np.where(hit, i, target)
        region = np.where(hit, which, region)
        point[hit] = ob[hit] + entry[hit, None] * db[hit]
    return target, best, point, region


def tablets_in_a_box(rng, n, box, g):
    """n tablets of random orientation whose bounding balls do not overlap."""
    rb = g.bounding_radius
    x = []
    while len(x) < n:
        c = rng.uniform(-box / 2 + rb, box / 2 - rb, 3)
        if not x or np.min(np.linalg.norm(np.array(x) - c, axis=1)) > 2.0 * rb:
            x.append(c)
    return np.array(x), unit(rng.normal(size=(n, 4)))


def trace(rt, x, q, o, d):
    K = len(o)
    target = np.empty(K, np.intc)
    t = np.empty(K)
    p = np.empty((K, 3))
    region = np.empty(K, np.int8)
    rt.trace(np.ascontiguousarray(x, float), np.ascontiguousarray(q, float),
             np.ascontiguousarray(o, float), np.ascontiguousarray(d, float), target, t, p, region)
    return target, t, p, region


def test_grid_walk_finds_the_same_first_hits_as_a_loop_over_all_particles():
    rng = np.random.default_rng(5)
    g = DEFAULT
    rb = g.bounding_radius
    x, q = tablets_in_a_box(rng, 250, 0.08, g)
    # origins in the box between the tablets, far outside it, and axis-parallel rays
    inner = rng.uniform(-0.04, 0.04, (4000, 3))
    ob_all = [(inner - xi) @ Ri for xi, Ri in zip(x, rotation(q))]
    free = np.all([sdf(g, ob) > 1e-6 for ob in ob_all], axis=0)
    inner = inner[free][:1500]
    d_inner = unit(rng.normal(size=(len(inner), 3)))
    outer_dir = unit(rng.normal(size=(600, 3)))
    outer = -0.25 * outer_dir + rng.uniform(-0.02, 0.02, (600, 3))
    axes = np.repeat(np.vstack([np.eye(3), -np.eye(3)]), 100, axis=0)
    axis_o = rng.uniform(-0.03, 0.03, (600, 3)) - 0.2 * axes
    o = np.vstack([inner, outer, axis_o])
    d = np.vstack([d_inner, outer_dir, axes])
    rt = sp.RayTracer(len(x), sp.kernel_shape(g), 0.0, 0.0)
    target, t, p, region = trace(rt, x, q, o, d)
    assert min(rt.grid_shape) >= 5 and rt.n_entries >= len(x)
    ref_target, ref_t, ref_p, ref_region = numpy_tablet_hits(g, x, q, o, d)
    assert 0.3 * len(o) < np.count_nonzero(ref_target >= 0) < 0.95 * len(o)
    np.testing.assert_array_equal(target, ref_target)
    hit = target >= 0
    assert np.max(np.abs(t[hit] - ref_t[hit])) < 1e-9
    assert np.max(np.linalg.norm(p[hit] - ref_p[hit], axis=1)) < 1e-9
    assert np.mean(region[hit] == ref_region[hit]) > 0.999     # rims: ties of the quadratics
    assert np.all(np.isinf(t[~hit])) and np.all(region[~hit] == -1)
    # the same call again, and with two threads: identical
    again = trace(rt, x, q, o, d)
    for a, b in zip(again, (target, t, p, region)):
        np.testing.assert_array_equal(a, b)
    if sp.OPENMP:
        rt.set_threads(2)
        for a, b in zip(trace(rt, x, q, o, d), (target, t, p, region)):
            np.testing.assert_array_equal(a, b)


def test_grid_walk_with_spheres_and_capsules():
    rng = np.random.default_rng(8)
    for g in (SPHERE, CAPSULE):
        x, q = tablets_in_a_box(rng, 120, 0.08, g)
        o, d = random_rays(rng, 800, np.zeros(3), 0.02, spread=1.0)
        rt = sp.RayTracer(len(x), sp.kernel_shape(g), 0.0, 0.0)
        target, t, p, region = trace(rt, x, q, o, d)
        # brute force: every particle with the kernel's own single-particle test, which
        # the reference test above checks; here only the walk is under test
        best = np.full(len(o), np.inf)
        ref = np.full(len(o), -4)
        for k in range(len(o)):
            for i in np.flatnonzero(np.linalg.norm(np.cross(x - o[k], d[k]), axis=1) < g.bounding_radius * 1.01):
                h = sp.intersect_one(sp.kernel_shape(g), x[i], q[i], o[k], d[k])
                if h is not None and h[0] < best[k]:
                    best[k], ref[k] = h[0], i
        np.testing.assert_array_equal(target, ref)
        assert np.count_nonzero(ref >= 0) > 0.2 * len(o)
        np.testing.assert_allclose(t[ref >= 0], best[ref >= 0], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------
# shading and projected areas

def segment(R, h):
    """Area of the part of a disc of radius R beyond a chord at distance h from its centre."""
    return R * R * math.acos(h / R) - h * math.sqrt(R * R - h * h)


def beam(centre, d, u, w, half, n):
    """A parallel beam along d over the square [-half, half]^2 of axes u, w (n x n rays
    at the cell centres), starting 0.05 m before ``centre``: (origins, directions,
    cell area)."""
    s = (np.arange(n) + 0.5) / n * 2 * half - half
    a, b = np.meshgrid(s, s, indexing="ij")
    o = centre - 0.05 * d + a.reshape(-1, 1) * u + b.reshape(-1, 1) * w
    return o, np.tile(d, (len(o), 1)), (2 * half / n) ** 2


def test_a_tablet_directly_behind_another_collects_nothing():
    rng = np.random.default_rng(2)
    g = DEFAULT
    rb = g.bounding_radius
    nozzle = np.array([0.0, 0.0, 0.1])
    for q in ([1.0, 0, 0, 0], [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]):   # face-on, edge-on
        x = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -3 * rb]])
        aim = rng.uniform(-1.5 * rb, 1.5 * rb, (20000, 3)) * [1, 1, 0]
        d = unit(aim - nozzle)
        rt = sp.RayTracer(2, sp.kernel_shape(g), 0.0, 0.0)
        target, *_ = trace(rt, x, np.array([q, q]), np.tile(nozzle, (len(d), 1)), d)
        assert np.count_nonzero(target == 0) > 2000
        assert np.count_nonzero(target == 1) == 0


def test_face_on_rays_hit_the_facing_cap():
    g = DEFAULT
    r, a, R1 = g.rim_radius, 0.5 * g.edge_thickness, g.band_radius
    rng = np.random.default_rng(3)
    # a nozzle on the axis, aimed inside the rim circle: the upper cap only
    nozzle = np.array([0.0, 0.0, 0.1])
    rho = r * np.sqrt(rng.random(20000)) * (1 - 1e-9)
    phi = rng.uniform(0, 2 * math.pi, 20000)
    aim = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), np.full(20000, a)])
    rt = sp.RayTracer(1, sp.kernel_shape(g), 0.0, 0.0)
    target, t, p, region = trace(rt, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]),
                                 np.tile(nozzle, (20000, 1)), unit(aim - nozzle))
    assert np.all(target == 0) and np.all(region == 0) and np.all(p[:, 2] > a)
    # a parallel beam down the axis also meets the band's upper half, which bulges out
    # to R1 > r: projected areas pi r^2 (cap) and pi (R1^2 - r^2) = pi a^2 (band)
    o, d, cell = beam(np.zeros(3), np.array([0.0, 0, -1]), np.array([1.0, 0, 0]),
                      np.array([0.0, 1, 0]), 1.02 * R1, 500)
    target, t, p, region = trace(rt, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), o, d)
    assert not np.any(region == 1)
    assert np.all(p[region == 2, 2] > 0)
    assert cell * np.count_nonzero(region == 0) == pytest.approx(math.pi * r * r, rel=0.01)
    assert cell * np.count_nonzero(region == 2) == pytest.approx(math.pi * a * a, rel=0.01)


@pytest.mark.parametrize("geometry", [DEFAULT, DOMED], ids=["default", "domed"])
def test_edge_on_beam_splits_by_projected_area(geometry):
    """Seen edge-on, the tablet's silhouette is its meridian profile: the band is the
    disc of radius R1 between z = -+L1/2, each cap the segment of its circle beyond the
    chord at distance Z + L1/2 from that circle's centre."""
    g = geometry
    a, R1, R2, Z = 0.5 * g.edge_thickness, g.band_radius, g.cap_radius, g.cap_offset
    band_area = math.pi * R1 * R1 - 2 * segment(R1, a)
    cap_area = segment(R2, Z + a)
    rng = np.random.default_rng(4)
    q = unit(rng.normal(size=4))
    R = rotation(q)[0]
    psi = rng.uniform(0, 2 * math.pi)
    d = R @ [math.cos(psi), math.sin(psi), 0.0]          # perpendicular to the axis
    axis = R @ [0.0, 0.0, 1.0]
    # the beam's square turned about d, so that no pixel row lines up with the rims
    u = math.cos(0.37) * axis + math.sin(0.37) * np.cross(d, axis)
    w = np.cross(d, u)
    centre = np.array([0.01, -0.02, 0.005])
    o, dirs, cell = beam(centre, d, u, w, 1.02 * g.bounding_radius, 600)
    rt = sp.RayTracer(1, sp.kernel_shape(g), 0.0, 0.0)
    target, t, p, region = trace(rt, centre[None, :], q[None, :], o, dirs)
    toward = p @ (R.T @ -d)                               # > 0 on the side facing the beam
    assert np.all(toward[target == 0] > 0)
    for reg, expected in ((0, cap_area), (1, cap_area), (2, band_area)):
        assert cell * np.count_nonzero(region == reg) == pytest.approx(expected, rel=0.003)


# ---------------------------------------------------------------------------------
# walls

def test_rays_from_inside_the_drum_end_on_its_walls():
    rng = np.random.default_rng(6)
    R, W = 0.2, 0.12
    K = 5000
    rho = R * np.sqrt(rng.random(K)) * 0.999
    th = rng.uniform(0, 2 * math.pi, K)
    o = np.column_stack([rho * np.cos(th), rng.uniform(-W / 2, W / 2, K) * 0.999, rho * np.sin(th)])
    d = unit(rng.normal(size=(K, 3)))
    d[:10] = [0, 1, 0]                                     # along the axis: an end wall
    d[10:20] = [1, 0, 0]                                   # across it: the cylinder
    rt = sp.RayTracer(0, sp.kernel_shape(DEFAULT), R, W)
    target, t, p, region = trace(rt, np.zeros((0, 3)), np.zeros((0, 4)), o, d)
    assert set(np.unique(target)) == {-1, -2}               # no ray missed
    assert np.all(target[:10] == -2) and np.all(target[10:20] == -1)
    np.testing.assert_allclose(p, o + t[:, None] * d, atol=1e-15)
    cyl, end = target == -1, target == -2
    assert np.max(np.abs(np.hypot(p[cyl, 0], p[cyl, 2]) - R)) < 1e-12
    assert np.all(np.abs(p[cyl, 1]) <= W / 2 + 1e-12)
    assert np.max(np.abs(np.abs(p[end, 1]) - W / 2)) < 1e-12
    assert np.all(np.hypot(p[end, 0], p[end, 2]) <= R + 1e-12)
    assert np.all(t > 0) and np.all(region == -1)


def test_the_nearest_of_particle_and_wall_wins_and_the_floor_is_hit():
    g = DEFAULT
    x = np.array([[0.0, 0.0, -0.1]])
    q = np.array([[1.0, 0, 0, 0]])
    o = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.05, 0.0, 0.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    rt = sp.RayTracer(1, sp.kernel_shape(g), 0.2, 0.1)
    target, t, p, region = trace(rt, x, q, o, d)
    assert list(target) == [0, -1, -1]
    assert t[0] == pytest.approx(0.1 - 0.5 * g.center_thickness, abs=1e-15) and region[0] == 0
    assert t[1] == pytest.approx(0.2) and t[2] == pytest.approx(math.sqrt(0.2 ** 2 - 0.05 ** 2))
    # from outside the drum, beside it and along the axis: the end discs end at R
    outside = trace(rt, x, q, np.array([[0.3, 0.2, 0.0], [0.1, 0.2, 0.0]]), np.array([[0, -1.0, 0], [0, -1.0, 0]]))
    assert list(outside[0]) == [-4, -2] and outside[1][1] == pytest.approx(0.15)
    floor = sp.RayTracer(1, sp.kernel_shape(g), 0.0, 0.0, floor=([0, 0, -0.05], [0, 0, 1]))
    target, t, p, region = trace(floor, x, q, o, d)
    assert list(target) == [-3, -4, -3]
    assert t[0] == pytest.approx(0.05) and p[2] == pytest.approx([0.05, 0, -0.05])


# ---------------------------------------------------------------------------------
# body-frame bins

def surface_samples(g, n, rng):
    """Uniform points on the surface, by region: each feature's whole sphere (or plane,
    cylinder) sampled uniformly, kept where it is the shape's surface; the features'
    counts are proportional to their areas, computed here from the profile."""
    pts, regs = [], []

    def on_sphere(c, R, m):
        return c + R * unit(rng.normal(size=(m, 3)))

    if g.name == "tablet":
        r, a, h = g.rim_radius, 0.5 * g.edge_thickness, g.cap_height
        cap = math.pi * (r * r + h * h) if not g.is_flat else math.pi * r * r   # spherical cap
        band = 2 * math.pi * g.band_radius * 2 * a
        total = 2 * cap + band
        for reg, area in ((0, cap), (1, cap), (2, band)):
            want = int(round(n * area / total))
            if want == 0:
                continue
            got = []
            while sum(len(v) for v in got) < want:
                if reg == 2:
                    s = on_sphere(np.zeros(3), g.band_radius, 4 * want)
                    s = s[np.abs(s[:, 2]) <= a]
                elif g.is_flat:
                    s = rng.uniform(-r, r, (4 * want, 3))
                    s = s[np.hypot(s[:, 0], s[:, 1]) <= r]
                    s[:, 2] = a if reg == 0 else -a
                else:
                    Z = g.cap_offset * (-1 if reg == 0 else 1)
                    s = on_sphere(np.array([0, 0, Z]), g.cap_radius, 4 * want)
                    s = s[(s[:, 2] >= a) if reg == 0 else (s[:, 2] <= -a)]
                got.append(s)
            pts.append(np.vstack(got)[:want]); regs.append(np.full(want, reg))
    elif g.name == "sphere":
        pts.append(on_sphere(np.zeros(3), g.radius, n)); regs.append(np.zeros(n, int))
    else:
        r, l = g.radius, g.half_segment
        hemi, cyl = 2 * math.pi * r * r, 2 * math.pi * r * 2 * l
        for reg, area in ((0, hemi), (1, hemi), (2, cyl)):
            want = int(round(n * area / (2 * hemi + cyl)))
            if reg == 2:
                th = rng.uniform(0, 2 * math.pi, want)
                s = np.column_stack([r * np.cos(th), r * np.sin(th), rng.uniform(-l, l, want)])
            else:
                zc = l if reg == 0 else -l
                s = on_sphere(np.array([0, 0, zc]), r, 3 * want)
                s = s[(s[:, 2] >= l) if reg == 0 else (s[:, 2] <= -l)][:want]
            pts.append(s); regs.append(np.full(len(s), reg))
    return np.vstack(pts), np.concatenate(regs)


def independent_area(g):
    """Surface area from the profile: caps pi (r^2 + h^2), band 2 pi R1 L1; flat faces
    pi r^2; sphere 4 pi r^2; capsule 4 pi r^2 + 2 pi r (2 l)."""
    if g.name == "tablet":
        r, h = g.rim_radius, g.cap_height
        return 2 * math.pi * (r * r + h * h) + 2 * math.pi * g.band_radius * g.edge_thickness
    if g.name == "sphere":
        return math.pi * g.diameter ** 2
    return 4 * math.pi * g.radius ** 2 + 4 * math.pi * g.radius * g.half_segment


@pytest.mark.parametrize("geometry", [DEFAULT, FLAT, LENS, DOMED, SPHERE, CAPSULE],
                         ids=["default", "flat", "lens", "domed", "sphere", "capsule"])
def test_bins_are_equal_area_and_uniform_points_fill_them_by_area(geometry):
    layout = layout_for(geometry, sectors=8)
    B = layout.n_bins
    assert 24 <= B <= 96
    area = layout.area
    assert area.sum() == pytest.approx(independent_area(geometry), rel=1e-9)
    assert surface_area(geometry) == pytest.approx(independent_area(geometry), rel=1e-12)
    for f in np.unique(layout.feature):
        a = area[layout.feature == f]
        assert np.ptp(a) <= 1e-12 * a.max()                    # equal within a feature
    assert area.max() / area.min() < 1.6                       # and about equal across
    rng = np.random.default_rng(9)
    n = 60000
    pts, reg = surface_samples(geometry, n, rng)
    b = layout.bin_of(pts, reg)
    counts = np.bincount(b, minlength=B)
    expected = len(pts) * area / area.sum()
    chi2 = np.sum((counts - expected) ** 2 / expected)
    assert chi2 < (B - 1) + 5 * math.sqrt(2 * (B - 1))
    np.testing.assert_array_equal(layout.feature[b], reg)
    # the centres lie on the surface, each in its own bin
    if geometry.name != "capsule":
        np.testing.assert_allclose(sdf(geometry, layout.centre), 0, atol=1e-12)
    np.testing.assert_array_equal(layout.bin_of(layout.centre, layout.feature), np.arange(B))
    # the attrs round trip
    again = BinLayout.from_attrs(layout.attrs())
    np.testing.assert_array_equal(again.bin_of(pts, reg), b)


@pytest.mark.parametrize("geometry", [DEFAULT, FLAT, DOMED], ids=["default", "flat", "domed"])
def test_the_cap_ring_at_the_rim_is_a_row_of_its_own(geometry):
    layout = layout_for(geometry, sectors=8)
    a = 0.5 * geometry.edge_thickness
    r = geometry.rim_radius
    # points just inside the upper cap and just inside the band, at the rim
    eps = 1e-7
    phi = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    if geometry.is_flat:
        cap_pt = np.column_stack([(r - eps) * np.cos(phi), (r - eps) * np.sin(phi), np.full(16, a)])
        pole = np.array([[1e-6, 0, a]])
    else:
        zc = a + eps
        rho = math.sqrt(geometry.cap_radius ** 2 - (zc + geometry.cap_offset) ** 2)
        cap_pt = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), np.full(16, zc)])
        pole = np.array([[0, 0, 0.5 * geometry.center_thickness]])
    zb = a - eps
    rb = math.sqrt(geometry.band_radius ** 2 - zb * zb)
    band_pt = np.column_stack([rb * np.cos(phi), rb * np.sin(phi), np.full(16, zb)])
    rim_row = layout.row[layout.bin_of(cap_pt, np.zeros(16, int))]
    band_row = layout.row[layout.bin_of(band_pt, np.full(16, 2))]
    pole_row = layout.row[layout.bin_of(pole, [0])]
    assert len(set(rim_row)) == 1 and len(set(band_row)) == 1
    assert rim_row[0] != pole_row[0] and rim_row[0] != band_row[0]
    assert layout.row_feature[rim_row[0]] == 0 and layout.row_feature[band_row[0]] == 2
    assert band_row[0] == rim_row[0] + 1                   # adjacent rows of the map
    # the rim ring's row ends at the rim
    edge = layout.row_hi[rim_row[0]]
    assert edge == pytest.approx(r if geometry.is_flat else a, abs=1e-15)


def test_kernel_hits_bin_into_the_layout():
    """The kernel's body points and regions feed bin_of directly: a face-on beam on a
    tablet fills only upper-cap bins and the band's upper half."""
    g = DEFAULT
    layout = layout_for(g)
    o, d, _ = beam(np.zeros(3), np.array([0.0, 0, -1]), np.array([1.0, 0, 0]),
                   np.array([0.0, 1, 0]), 1.02 * g.band_radius, 200)
    rt = sp.RayTracer(1, sp.kernel_shape(g), 0.0, 0.0)
    target, t, p, region = trace(rt, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), o, d)
    hit = target == 0
    b = layout.bin_of(p[hit], region[hit])
    assert set(layout.feature[b]) == {0, 2}
    assert np.all(layout.lo[b[region[hit] == 2], 0] > 0)   # upper band rows only
