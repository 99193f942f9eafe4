"""Tablet, sphere and capsule mass properties against independent quadratures written here."""

import math

import numpy as np
import pytest

from pancoat.core.shapes import (
    CapsuleGeometry,
    ShapeError,
    SphereGeometry,
    TabletGeometry,
    equal_volume_sphere_diameter,
    lever_terms,
    validate_tablet,
)

MM = 1e-3

# (edge_thickness, center_thickness, diameter) in mm
CASES = {
    "420mg": (3.3, 5.1, 10.5),
    "drum": (3.2, 5.1, 8.0),
    "flat": (3.0, 3.0, 8.0),
    "lens": (0.0, 4.0, 10.0),
    "thin": (0.5, 0.8, 10.0),
    "near_spherical": (0.5, 9.9, 10.0),
    "hemispherical_lens": (0.0, 10.0, 10.0),
}


def _reference(L1, L2, L3, density):
    """Volume, I_x, I_z by Gauss-Legendre in z on each smooth piece of the profile.

    The radii come from the dissertation's own forms (Z = R2 cos(beta) - R1 sin(alpha)),
    not from the module, and r(z)^2 is evaluated directly as the distance to a sphere
    centre.  The integrands are polynomials in z of degree <= 6, so 8 nodes are exact.
    """
    r_rim = L3 / 2
    R1 = math.sqrt(r_rim**2 + (L1 / 2) ** 2)
    alpha = math.atan(L1 / L3)
    nodes, weights = np.polynomial.legendre.leggauss(8)

    def integrate(r2_of_z, z0, z1):
        z = 0.5 * (z1 - z0) * nodes + 0.5 * (z1 + z0)
        w = 0.5 * (z1 - z0) * weights
        r2 = r2_of_z(z)
        vol = math.pi * np.sum(w * r2)
        i_z = density * np.sum(w * math.pi * r2**2 / 2)
        i_x = density * np.sum(w * (math.pi * r2**2 / 4 + math.pi * r2 * z**2))
        return np.array([vol, i_x, i_z])

    total = np.zeros(3)
    if L1 > 0:
        total += integrate(lambda z: R1**2 - z**2, -L1 / 2, L1 / 2)
    if L2 > L1:
        h = (L2 - L1) / 2
        R2 = (r_rim**2 + h**2) / (2 * h)
        beta = math.asin(r_rim / R2)
        Z = R2 * math.cos(beta) - R1 * math.sin(alpha)
        total += integrate(lambda z: R2**2 - (z + Z) ** 2, L1 / 2, L2 / 2)  # top cap
        total += integrate(lambda z: R2**2 - (z - Z) ** 2, -L2 / 2, -L1 / 2)  # bottom cap
    return total


@pytest.mark.parametrize("name", CASES)
def test_mass_properties_match_quadrature(name):
    L1, L2, L3 = (x * MM for x in CASES[name])
    rho = 1100.0
    assert_mass_properties(TabletGeometry(L1, L2, L3), rho, *_reference(L1, L2, L3, rho), rel=1e-9)


def assert_mass_properties(shape, rho, vol, i_perp, i_axis, rel):
    """A body of revolution about its z axis: volume, mass and inertia against a reference."""
    ixx, iyy, izz = shape.inertia(rho)
    assert shape.volume == pytest.approx(vol, rel=rel)
    assert ixx == pytest.approx(i_perp, rel=rel)
    assert iyy == ixx
    assert izz == pytest.approx(i_axis, rel=rel)
    assert shape.mass(rho) == pytest.approx(rho * vol, rel=rel)


def test_420mg_tablet():
    t = TabletGeometry(3.3 * MM, 5.1 * MM, 10.5 * MM)
    assert t.mass(1100.0) * 1e6 == pytest.approx(421.6, abs=0.1)  # mg
    assert t.cap_radius * 1e3 == pytest.approx(15.76, abs=0.01)
    assert t.band_radius == pytest.approx(math.hypot(5.25e-3, 1.65e-3), rel=1e-15)
    assert t.cap_offset == pytest.approx(t.cap_radius - 2.55e-3, rel=1e-15)
    assert t.alpha == pytest.approx(math.atan(3.3 / 10.5), rel=1e-14)
    assert t.beta == pytest.approx(math.asin(10.5e-3 / (2 * t.cap_radius)), rel=1e-12)
    assert t.bounding_radius == pytest.approx(t.band_radius)
    assert not t.is_flat


def test_top_cap_passes_through_rim_and_apex():
    t = TabletGeometry(3.3 * MM, 5.1 * MM, 10.5 * MM)
    R2, Z = t.cap_radius, t.cap_offset
    assert math.hypot(t.rim_radius, t.edge_thickness / 2 + Z) == pytest.approx(R2, rel=1e-14)
    assert -Z + R2 == pytest.approx(t.center_thickness / 2, rel=1e-14)


def test_kernel_params_keys_and_values():
    t = TabletGeometry(3.2 * MM, 5.1 * MM, 8 * MM)
    p = t.kernel_params()
    assert set(p) == {
        "R1", "R2", "Z", "rim_radius", "half_edge", "half_center",
        "cos_beta", "sin_alpha", "bounding_radius", "flat",
    }
    assert p["R1"] == t.band_radius and p["R2"] == t.cap_radius and p["Z"] == t.cap_offset
    assert p["rim_radius"] == 4 * MM and p["half_edge"] == 1.6 * MM and p["half_center"] == 2.55 * MM
    assert p["cos_beta"] == pytest.approx(math.cos(t.beta), rel=1e-14)
    assert p["sin_alpha"] == pytest.approx(math.sin(t.alpha), rel=1e-14)
    assert p["flat"] == 0 and isinstance(p["flat"], int)


def test_flat_tablet():
    t = TabletGeometry(3 * MM, 3 * MM, 8 * MM)
    assert t.is_flat
    assert t.cap_radius == math.inf and t.cap_offset == math.inf and t.beta == 0.0
    p = t.kernel_params()
    assert (p["R2"], p["Z"], p["cos_beta"], p["flat"]) == (0.0, 0.0, 1.0, 1)
    assert all(math.isfinite(v) for v in p.values())
    # band only: V = pi int_{-a}^{a} (R1^2 - z^2) dz
    a, R1sq = 1.5 * MM, t.band_radius**2
    assert t.volume == pytest.approx(math.pi * (2 * R1sq * a - 2 * a**3 / 3), rel=1e-13)


def test_nearly_flat_is_continuous_with_flat():
    flat = TabletGeometry(3 * MM, 3 * MM, 8 * MM)
    almost = TabletGeometry(3 * MM, 3 * MM * (1 + 1e-12), 8 * MM)
    assert almost.volume == pytest.approx(flat.volume, rel=1e-11)
    assert almost.inertia(1000.0)[0] == pytest.approx(flat.inertia(1000.0)[0], rel=1e-11)


def test_lens_has_no_band():
    t = TabletGeometry(0.0, 4 * MM, 10 * MM)
    assert t.alpha == 0.0 and t.kernel_params()["sin_alpha"] == 0.0
    h, r = 2 * MM, 5 * MM
    assert t.volume == pytest.approx(2 * math.pi * h * (3 * r**2 + h**2) / 6, rel=1e-13)


def test_sphere_limits():
    rho = 1000.0
    # A lens with hemispherical caps is exactly a sphere of diameter L3.
    t = TabletGeometry(0.0, 10 * MM, 10 * MM)
    s = SphereGeometry(10 * MM)
    assert t.volume == pytest.approx(s.volume, rel=1e-13)
    assert t.inertia(rho) == pytest.approx(s.inertia(rho), rel=1e-13)
    # So is a tablet with L2 = 2 R1 (caps = band sphere).
    t2 = TabletGeometry(2 * MM, math.hypot(8 * MM, 2 * MM), 8 * MM)
    s2 = SphereGeometry(2 * t2.band_radius)
    assert t2.cap_offset == pytest.approx(0.0, abs=1e-15)
    assert t2.volume == pytest.approx(s2.volume, rel=1e-12)
    assert t2.inertia(rho) == pytest.approx(s2.inertia(rho), rel=1e-12)
    # Near-spherical (0.5, 9.9, 10 mm) approaches the 10 mm sphere.
    n = TabletGeometry(0.5 * MM, 9.9 * MM, 10 * MM)
    assert n.volume == pytest.approx(s.volume, rel=0.015)
    assert n.inertia(rho) == pytest.approx(s.inertia(rho), rel=0.03)
    assert n.bounding_radius == pytest.approx(s.bounding_radius, rel=0.002)
    assert equal_volume_sphere_diameter(n) == pytest.approx(10 * MM, rel=0.005)


def test_sphere_geometry():
    s = SphereGeometry(2.0)
    assert s.radius == 1.0 and s.bounding_radius == 1.0
    assert s.volume == pytest.approx(4 / 3 * math.pi)
    m = s.mass(3.0)
    assert m == pytest.approx(4 * math.pi)
    assert s.inertia(3.0) == pytest.approx((0.4 * m,) * 3)
    with pytest.raises(ShapeError) as e:
        SphereGeometry(0.0)
    assert e.value.field == "diameter"


def test_equal_volume_sphere_of_drum_tablet():
    t = TabletGeometry(3.2 * MM, 5.1 * MM, 8 * MM)
    d = equal_volume_sphere_diameter(t)
    assert d * 1e3 == pytest.approx(7.56, abs=0.01)
    assert SphereGeometry(d).volume == pytest.approx(t.volume, rel=1e-13)


@pytest.mark.parametrize(
    "dims, field, fragment",
    [
        ((-1.0, 5.1, 8.0), "particles.edge_thickness", ">= 0"),
        ((3.2, 0.0, 8.0), "particles.center_thickness", "> 0"),
        ((3.2, 5.1, 0.0), "particles.diameter", "> 0"),
        ((3.2, 5.1, -8.0), "particles.diameter", "> 0"),
        ((5.2, 5.1, 8.0), "particles.edge_thickness", "at most particles.center_thickness = 5.1 mm"),
        ((6.0, 7.0, 5.0), "particles.edge_thickness", "less than particles.diameter = 5 mm"),
        ((8.0, 9.0, 8.0), "particles.edge_thickness", "less than particles.diameter"),
        ((1.0, 12.0, 10.0), "particles.center_thickness", "not convex"),  # R2 < R1
        ((0.0, 12.0, 10.0), "particles.center_thickness", "not convex"),  # deeper than a hemisphere
    ],
)
def test_invalid_tablets_name_the_field(dims, field, fragment):
    with pytest.raises(ShapeError) as e:
        validate_tablet(*(x * MM for x in dims))
    assert e.value.field == field
    assert str(e.value).startswith(field + " = ")
    assert fragment in str(e.value)
    assert "\n" not in str(e.value)
    assert isinstance(e.value, ValueError)


def test_error_message_in_millimetres():
    with pytest.raises(ShapeError) as e:
        validate_tablet(6 * MM, 7 * MM, 5 * MM)
    assert str(e.value) == "particles.edge_thickness = 6 mm must be less than particles.diameter = 5 mm"


def test_non_convex_rule_is_r2_below_r1():
    # Just inside and just outside the convexity limit L2 = 2 R1.
    L1, L3 = 2 * MM, 8 * MM
    limit = math.hypot(L3, L1)
    ok = TabletGeometry(L1, limit * (1 - 1e-6), L3)
    assert ok.cap_radius >= ok.band_radius
    assert ok.beta <= math.pi / 2 - ok.alpha + 1e-9
    with pytest.raises(ShapeError):
        validate_tablet(L1, limit * (1 + 1e-6), L3)


def test_geometry_validates_on_construction_and_bool_is_not_a_length():
    with pytest.raises(ShapeError) as e:
        TabletGeometry(5 * MM, 4 * MM, 8 * MM)
    assert e.value.field == "edge_thickness"
    with pytest.raises(ShapeError):
        validate_tablet(True, 5 * MM, 8 * MM)
    with pytest.raises(ShapeError):
        validate_tablet(1 * MM, float("nan"), 8 * MM)


@pytest.mark.parametrize("dims", [(3.3e-3, 5.1e-3, 10.5e-3), (2e-3, 2e-3, 8e-3), (0.0, 4e-3, 8e-3)])
def test_outline_revolves_to_the_exact_volume(dims):
    """The drawing outline lies on the surface: revolved (Pappus on the polygon), it
    converges to the exact volume from below, within 0.1 % at 200 points per arc."""
    g = TabletGeometry(*dims)
    r, z = (np.asarray(v) for v in g.outline(200))
    assert z[0] == pytest.approx(-dims[1] / 2) and z[-1] == pytest.approx(dims[1] / 2)
    assert r[0] == 0 and r[-1] == 0 and np.all(np.diff(z) >= 0)
    assert r.max() == pytest.approx(g.band_radius)        # the band bulges past the rims
    rims = np.isclose(r, dims[2] / 2, rtol=1e-12) & np.isclose(np.abs(z), dims[0] / 2, rtol=1e-12, atol=1e-15)
    assert rims.sum() == (2 if dims[0] > 0 else 1)
    # solid of revolution of the piecewise-linear profile: sum of frustum volumes
    vol = np.sum(np.pi * np.diff(z) * (r[1:] ** 2 + r[1:] * r[:-1] + r[:-1] ** 2) / 3)
    assert g.volume * 0.999 < vol <= g.volume * (1 + 1e-12)


# -- capsule ---------------------------------------------------------------------------
# (diameter, length) in mm: a sphere, short, the drum test's and a long capsule
CAPSULES = [(6.0, 6.0), (6.0, 9.0), (6.0, 15.0), (4.0, 20.0)]


def _capsule_slices(d, L, density):
    """Volume, I_perp, I_axis of the capsule as a stack of discs in z (Gauss-Legendre on
    each smooth piece of r(z)^2 = r^2 - max(|z| - l, 0)^2, the distance-to-segment
    definition of the solid; degree <= 6 integrands, so 8 nodes are exact)."""
    r = d / 2
    l = L / 2 - r
    nodes, weights = np.polynomial.legendre.leggauss(8)
    total = np.zeros(3)
    pieces = [(-l, l), (l, l + r), (-l - r, -l)] if l > 0 else [(-r, r)]
    for z0, z1 in pieces:
        z = 0.5 * (z1 - z0) * nodes + 0.5 * (z1 + z0)
        w = 0.5 * (z1 - z0) * weights
        r2 = r * r - np.maximum(np.abs(z) - l, 0.0) ** 2
        total += [math.pi * np.sum(w * r2),
                  density * np.sum(w * (math.pi * r2**2 / 4 + math.pi * r2 * z**2)),
                  density * np.sum(w * math.pi * r2**2 / 2)]
    return total


def _capsule_monte_carlo(d, L, density, n=2_000_000, seed=12345):
    """Volume and the three moments about the centre from points uniform in the bounding
    box, kept when within r of the axis segment (a 3-d integral independent of any
    decomposition).  With 2e6 points the relative standard error is below 1e-3."""
    r = d / 2
    l = L / 2 - r
    rng = np.random.default_rng(seed)
    p = (rng.random((n, 3)) - 0.5) * np.array([d, d, L])
    zc = np.clip(p[:, 2], -l, l)
    inside = p[:, 0] ** 2 + p[:, 1] ** 2 + (p[:, 2] - zc) ** 2 <= r * r
    box = d * d * L
    q = p[inside]
    cell = density * box / n
    x2, y2, z2 = (q * q).T
    return (box * inside.mean(), cell * np.sum(y2 + z2), cell * np.sum(x2 + z2), cell * np.sum(x2 + y2))


@pytest.mark.parametrize("dims", CAPSULES)
def test_capsule_mass_properties_match_slice_quadrature(dims):
    d, L = (x * MM for x in dims)
    rho = 1200.0
    assert_mass_properties(CapsuleGeometry(d, L), rho, *_capsule_slices(d, L, rho), rel=1e-12)


@pytest.mark.parametrize("dims", [(6.0, 15.0), (4.0, 20.0)])
def test_capsule_mass_properties_match_monte_carlo(dims):
    d, L = (x * MM for x in dims)
    rho = 1200.0
    c = CapsuleGeometry(d, L)
    vol, ixx, iyy, izz = _capsule_monte_carlo(d, L, rho)
    got = c.inertia(rho)
    assert c.volume == pytest.approx(vol, rel=5e-3)
    assert got[0] == pytest.approx(ixx, rel=1e-2)
    assert got[1] == pytest.approx(iyy, rel=1e-2)
    assert got[2] == pytest.approx(izz, rel=1e-2)


def test_capsule_of_length_equal_to_diameter_is_the_sphere():
    rho = 1100.0
    c, s = CapsuleGeometry(6 * MM, 6 * MM), SphereGeometry(6 * MM)
    assert c.half_segment == 0.0
    assert c.volume == pytest.approx(s.volume, rel=1e-13)
    assert c.inertia(rho) == pytest.approx(s.inertia(rho), rel=1e-13)
    assert c.bounding_radius == pytest.approx(s.bounding_radius, rel=1e-15)
    assert lever_terms(c, c.inertia(rho))[0] == pytest.approx(0.0, abs=1e-12 / c.mass(rho))


@pytest.mark.parametrize("dims", CAPSULES[1:])
def test_capsule_normal_lever_term_is_l2_over_i_perp(dims):
    """The worst normal lever arm is at the rim where cylinder meets cap: r x n = l
    (perpendicular to the axis), so w_n = l^2 / I_perp (closed form, I_perp from the
    slice quadrature)."""
    d, L = (x * MM for x in dims)
    rho = 1100.0
    c = CapsuleGeometry(d, L)
    l = L / 2 - d / 2
    i_perp = _capsule_slices(d, L, rho)[1]
    assert lever_terms(c, c.inertia(rho))[0] == pytest.approx(l * l / i_perp, rel=1e-9)
