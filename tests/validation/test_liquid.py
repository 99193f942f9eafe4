"""Table 4.4 and Fig. 4.25 set-ups: what physics guarantees (the thesis's numbers are
printed beside ours by `pancoat validate liquid` / `pancoat validate sticking`)."""
import pytest

from pancoat.validate_liquid import critical_height, liquid_table, rebound

DT = "auto"


@pytest.fixture(scope="module")
def dry():
    return rebound(0.12, None, DT)["rebound"]


def test_dry_rebound_is_the_restitution_of_table_4_1(dry):
    assert dry == pytest.approx(0.707 * (2 * 9.81 * 0.12) ** 0.5, rel=0.01)


def test_more_viscosity_never_rebounds_faster():
    for s_c in (1e-3, 1e-4, 1e-5):
        speeds = [rebound(0.12, liquid_table(cp, 0.00725, s_c), DT)["rebound"] for cp in (0, 1, 10, 50, 100, 200)]
        assert all(b <= a for a, b in zip(speeds, speeds[1:])), (s_c, speeds)
        assert speeds[-1] < speeds[0]


def test_larger_limiting_separation_never_rebounds_slower():
    for cp in (1.0, 10.0, 100.0):
        speeds = [rebound(0.12, liquid_table(cp, 0.00725, s_c), DT)["rebound"] for s_c in (1e-5, 3e-5, 1e-4, 3e-4, 1e-3)]
        assert all(b >= a for a, b in zip(speeds, speeds[1:])), (cp, speeds)


def test_capillary_alone_matters_less_than_viscosity_at_100_cp(dry):
    capillary = rebound(0.12, liquid_table(0.0, 0.0215, 1e-3), DT)["rebound"]
    viscous = rebound(0.12, liquid_table(100.0, 0.0, 1e-3), DT)["rebound"]
    assert 0.0 < dry - capillary < dry - viscous
    assert capillary < dry                     # the capillary bridge does take something


def test_sticking_height_is_a_sharp_boundary():
    """The bisection's answer brackets a real transition: just below it the tablet stays,
    just above it rebounds, and a more viscous oil at the same S_c needs a higher drop."""
    r = critical_height(100.0, 0.88e-3, DT, tol=2e-4)
    lo, hi = r["bracket"]
    liq = liquid_table(100.0, 0.021, 0.88e-3)
    assert rebound(lo, liq, DT)["rebound"] == 0.0 and rebound(hi, liq, DT)["rebound"] > 0.0
    thicker = critical_height(500.0, 0.88e-3, DT, tol=2e-4)["critical_height"]
    assert thicker > r["critical_height"]
