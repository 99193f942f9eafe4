"""Single-particle calibration helpers: Oliver-Pharr on synthetic curves of known E and
H, Table 3.1's eps, the drop test, and the refusals."""
import math

import numpy as np
import pytest

from pancoat.core import material_tests as mt


def synthetic_curve(E, H, *, n=1.5, nu=0.33, E_i=200e9, nu_i=0.3, p_max=0.08, diameter=1.5e-3,
                    indenter="sphere", noise=0.0, seed=0, points=120):
    """A loading-unloading curve that the Oliver-Pharr relations invert exactly to (E, H):
    A_c = P_max / H, h_c from A_c, S = 2 E_r sqrt(A_c / pi), h_m = h_c + eps P_max / S,
    h_0 = h_m - n P_max / S; unloading by Eq. 3.1, loading by a power 1.5 to the peak."""
    e_r = 1.0 / ((1 - nu ** 2) / E + (1 - nu_i ** 2) / E_i)
    a_c = p_max / H
    if indenter == "sphere":
        r = diameter / 2
        h_c = r - math.sqrt(r * r - a_c / math.pi)
    else:
        h_c = math.sqrt(a_c / 24.5)
    s = 2.0 * e_r * math.sqrt(a_c / math.pi)
    h_m = h_c + mt.epsilon_of_exponent(n) * p_max / s
    h_0 = h_m - n * p_max / s
    h_load = np.linspace(0.0, h_m, points)
    p_load = p_max * (h_load / h_m) ** 1.5
    h_un = np.linspace(h_m, h_0, points)[1:]
    p_un = p_max * ((h_un - h_0) / (h_m - h_0)) ** n
    rng = np.random.default_rng(seed)
    p_un = p_un + noise * p_max * rng.standard_normal(p_un.size)
    return np.concatenate([h_load, h_un]), np.concatenate([p_load, p_un])


def test_epsilon_gives_table_3_1():
    assert mt.epsilon_of_exponent(1.0) == 1.0
    assert mt.epsilon_of_exponent(1.5) == pytest.approx(0.75, abs=1e-12)
    assert mt.epsilon_of_exponent(2.0) == pytest.approx(0.7268, abs=1e-4)     # Table 3.1: 0.72


@pytest.mark.parametrize("indenter,n,E,H", [("sphere", 1.5, 3.0e9, 4e7), ("sphere", 1.3, 0.8e9, 1.5e7),
                                            ("berkovich", 1.4, 5.0e9, 3e8)])
def test_oliver_pharr_returns_a_known_modulus_and_hardness(indenter, n, E, H):
    h, p = synthetic_curve(E, H, n=n, indenter=indenter, p_max=0.08 if indenter == "sphere" else 0.005)
    r = mt.oliver_pharr(h, p, indenter=indenter)
    assert r.final_depth.value > 0 and not r.warnings       # a physical curve (h_0 above the surface)
    assert r.exponent.value == pytest.approx(n, rel=1e-6)
    assert r.youngs_modulus.value == pytest.approx(E, rel=1e-6)
    assert r.hardness.value == pytest.approx(H, rel=1e-6)
    assert r.keys["material.youngs_modulus"].value == r.youngs_modulus.value


def test_with_noise_within_2_percent_and_the_uncertainty_covers_the_error():
    E, H = 3.0e9, 4e7
    errs, zs = [], []
    for seed in range(20):
        h, p = synthetic_curve(E, H, noise=0.001, seed=seed)       # 0.1 % of P_max per point
        r = mt.oliver_pharr(h, p)
        errs.append(abs(r.youngs_modulus.value / E - 1))
        errs.append(abs(r.hardness.value / H - 1))
        zs.append((r.youngs_modulus.value - E) / r.youngs_modulus.sd)
    assert max(errs) < 0.02
    # the fit's standard uncertainty is honest: the errors scatter as about one sd
    assert 0.6 < np.std(zs) < 1.5


def test_the_printed_eq_3_4_is_not_what_is_computed():
    # Eq. 3.4 as printed (S / A_c) is not a pressure; the fix (S / sqrt(A_c)) gives E back
    E, H = 3.0e9, 4e7
    h, p = synthetic_curve(E, H)
    r = mt.oliver_pharr(h, p)
    printed = 0.5 * math.sqrt(math.pi) * r.stiffness.value / r.contact_area
    assert abs(printed / r.reduced_modulus.value - 1) > 10


def test_a_csv_in_nm_and_mn_reads_as_metres_and_newtons(tmp_path):
    h, p = synthetic_curve(3.0e9, 4e7)
    f = tmp_path / "curve.csv"
    f.write_text("depth_nm,load_mN\n" + "\n".join(f"{a * 1e9:.9g},{b * 1e3:.9g}" for a, b in zip(h, p)))
    hh, pp = mt.read_curve(str(f))
    assert np.allclose(hh, h, rtol=1e-8) and np.allclose(pp, p, rtol=1e-8, atol=1e-15)
    assert mt.oliver_pharr(hh, pp).youngs_modulus.value == pytest.approx(3.0e9, rel=1e-6)


@pytest.mark.parametrize("change,message", [
    (dict(indenter="cube"), "--indenter"), (dict(poisson=0.6), "--poisson"),
    (dict(fit_fraction=0.05), "--fit-fraction"), (dict(indenter_diameter=-1.0), "--indenter-diameter"),
    (dict(indenter_modulus=1e8), "--indenter-modulus")])
def test_bad_options_are_refused_naming_them(change, message):
    h, p = synthetic_curve(3.0e9, 4e7)
    with pytest.raises(mt.MaterialTestError, match=message):
        mt.oliver_pharr(h, p, **change)


def test_a_curve_without_an_unloading_branch_is_refused():
    h, p = synthetic_curve(3.0e9, 4e7)
    k = int(np.argmax(p))
    with pytest.raises(mt.MaterialTestError, match="unloading"):
        mt.oliver_pharr(h[:k + 2], p[:k + 2])
    rising = h.copy()
    rising[k + 1:] = h[k] + 1e-9 * np.arange(1, len(h) - k)    # deeper after the peak: not unloading
    with pytest.raises(mt.MaterialTestError, match="order measured"):
        mt.oliver_pharr(rising, p)


def test_drop_restitution_from_heights_and_speeds():
    r = mt.drop_restitution([0.10, 0.10, 0.20], [0.05, 0.049, 0.101])
    e = np.sqrt([0.5, 0.49, 0.505])
    assert r.restitution.value == pytest.approx(float(e.mean()))
    assert r.restitution.sd == pytest.approx(float(e.std(ddof=1) / math.sqrt(3)))
    assert r.energy_loss.value == pytest.approx(1 - float(e.mean()) ** 2)
    assert r.keys["material.restitution"].value == r.restitution.value
    s = mt.drop_restitution([1.4, 1.4], [1.0, 0.98], kind="speed")
    assert s.restitution.value == pytest.approx(0.707142857, rel=1e-6)
    with pytest.raises(mt.MaterialTestError, match="drop 2.*exceeds"):
        mt.drop_restitution([0.1, 0.1], [0.05, 0.2])


def test_a_final_depth_above_the_surface_is_warned_about():
    # A_c from H too small for this E: the fit puts h_0 below zero, i.e. above the surface
    h, p = synthetic_curve(3.0e9, 1.2e8)
    r = mt.oliver_pharr(h, p)
    assert r.final_depth.value < 0 and any("h_0" in w for w in r.warnings)
