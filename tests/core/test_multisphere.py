"""Multi-sphere tablets (Fig. 4.17): members inside the exact tablet, apart, symmetric,
mass properties of the union, and a closer fit as the count grows."""
import math

import numpy as np
import pytest

from pancoat.core.multisphere import SPHERE_COUNTS, depth_inside, place, tablet_surface_points
from pancoat.core.shapes import TabletGeometry

TABLE_4_1 = TabletGeometry(3.3e-3, 5.1e-3, 10.5e-3)
SHAPES = {"table 4.1": TABLE_4_1, "flat": TabletGeometry(3e-3, 3e-3, 8e-3),
          "lens": TabletGeometry(0.0, 4e-3, 10e-3)}


@pytest.fixture(scope="module")
def placed():
    out = {("table 4.1", n): place(TABLE_4_1, n) for n in SPHERE_COUNTS}
    for name in ("flat", "lens"):
        for n in (10, 178):
            out[(name, n)] = place(SHAPES[name], n)
    return out


def test_members_inside_apart_and_exactly_n(placed):
    for (name, n), ms in placed.items():
        c, r = ms.centres, ms.radius
        assert ms.count == n, (name, n)
        assert np.all(depth_inside(ms.tablet, c) >= r * (1 - 1e-9)), (name, n)
        d = np.linalg.norm(c[:, None] - c[None], axis=2)
        d[np.diag_indices(n)] = np.inf
        assert d.min() >= 2 * r * (1 - 1e-9), (name, n)
        # the fit is tight: some member touches the tablet's surface
        assert np.min(depth_inside(ms.tablet, c) - r) < 1e-9 * ms.tablet.diameter


def test_symmetric_centre_of_mass_and_diagonal_inertia(placed):
    rho = 1100.0
    for (name, n), ms in placed.items():
        c = ms.centres
        assert np.allclose(c.mean(axis=0), 0.0, atol=1e-15), (name, n)
        m = rho * 4 / 3 * math.pi * ms.radius ** 3
        # full tensor, independently: sum of member spheres + parallel axes
        tensor = np.zeros((3, 3))
        for p in c:
            tensor += 0.4 * m * ms.radius ** 2 * np.eye(3) + m * (p @ p * np.eye(3) - np.outer(p, p))
        ixx, iyy, izz = ms.inertia(rho)
        assert np.allclose(np.diag(tensor), [ixx, iyy, izz], rtol=1e-12)
        off = tensor - np.diag(np.diag(tensor))
        assert np.max(np.abs(off)) < 1e-9 * izz, (name, n)
        assert ixx == pytest.approx(iyy, rel=1e-9)
        assert ms.mass(rho) == pytest.approx(n * m) and ms.mass(rho) < ms.tablet.mass(rho)


def test_more_spheres_fit_the_tablet_closer(placed):
    for name in ("table 4.1", "flat", "lens"):
        few, many = placed[(name, 10)], placed[(name, 178)]
        assert many.fill_fraction > few.fill_fraction
        assert many.surface_gap(1500)[1] < few.surface_gap(1500)[1]


def test_surface_points_lie_on_the_surface():
    p = tablet_surface_points(TABLE_4_1, 500)
    assert np.max(np.abs(depth_inside(TABLE_4_1, p))) < 1e-12


def test_bad_count_is_refused():
    with pytest.raises(ValueError):
        place(TABLE_4_1, 0)
