"""Two-tablet collisions of Table 4.3: what physics guarantees (not the thesis numbers,
which `pancoat validate collisions` prints beside ours)."""
import numpy as np
import pytest

from pancoat.validate import OFFSETS, rebound


@pytest.fixture(scope="module")
def case_a():
    return [rebound(off, "A", "mindlin") for off in OFFSETS]


def test_centred_drop_same_orientation_gives_no_spin(case_a):
    assert abs(case_a[0]["spin"]) < 1e-6
    # and it does rebound
    assert case_a[0]["rebound_vz"] > 0.5


def test_case_a_spin_grows_with_offset(case_a):
    spins = [r["spin_x"] for r in case_a]
    # offset along +y: the upward push acts at -y of the moving tablet's centre -> clockwise about +x
    assert all(s < 0 for s in spins[1:]), spins
    mags = [abs(s) for s in spins]
    assert all(b > a for a, b in zip(mags, mags[1:])), spins


def test_tilted_drop_spins_even_when_centred():
    r = rebound(0.0, "B", "mindlin")
    assert abs(r["spin_x"]) > 1.0


def test_case_a_spin_is_bracketed_by_rigid_body_impacts(case_a):
    """Independent closed form: a rigid impact with the same normal and restitution gives
    the spin without friction (upper bound on the magnitude: friction opposes the spin
    here) and with Coulomb friction that sticks (lower bound: the tangential spring of
    Walton's model gives some spin back).  Our DEM must lie between the two."""
    from pancoat.validate import rigid_impact_case_a
    for r in case_a[1:]:
        w_free, w_stick = rigid_impact_case_a(r["offset"])
        assert abs(w_stick) * 0.95 <= abs(r["spin_x"]) <= abs(w_free) * 1.02, (r["offset"], r["spin_x"], w_free, w_stick)
