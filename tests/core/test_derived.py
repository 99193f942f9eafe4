"""core/derived.py: each derived parameter against an independent closed form or a direct
integration, and the scene, the time-step choice and the stability check taking their
values from it."""
import math

import numpy as np
import pytest

import factories
from pancoat.core import derived, simulation
from pancoat.core.scene import load_scene
from pancoat.core.shapes import lever_terms
from pancoat.core.simulation import body_mass_properties, contact_time, liquid_stiffness
from pancoat.core.stability import check_scene

K1 = 2.918e4          # Table 4.1 [N/m]
E_TABLET = 0.707


# -- the formulas ------------------------------------------------------------------------

@pytest.mark.parametrize("e", [0.1, 0.5, E_TABLET, 0.81, 1.0])
def test_unloading_stiffness_round_trips_to_the_restitution(e):
    k2 = derived.unloading_stiffness(K1, e)
    assert k2 >= K1
    assert derived.restitution_from_stiffness(K1, k2) == pytest.approx(e, rel=1e-14)


def test_unloading_stiffness_hand_values():
    assert derived.unloading_stiffness(K1, 1.0) == K1
    assert derived.unloading_stiffness(K1, 0.5) == pytest.approx(4.0 * K1, rel=1e-15)


@pytest.mark.parametrize("nu, ratio", [(0.0, 1.0), (1.0 / 3.0, 0.8), (0.5, 2.0 / 3.0), (0.33, 0.67 / 0.835)])
def test_mindlin_ratio_hand_values(nu, ratio):
    assert derived.mindlin_ratio(nu) == pytest.approx(ratio, rel=1e-14)


def test_tangential_stiffness_settings():
    nu, dy = 0.33, 1e-5
    assert derived.tangential_stiffness("mindlin", K1, nu, dy) == pytest.approx(K1 * 0.67 / 0.835, rel=1e-14)
    # Eq. 4.12 as printed: about 111 N/m for Table 4.1 (docs/physics.md §3)
    song = derived.tangential_stiffness("song-eq-4.12", K1, nu, dy)
    assert song == pytest.approx(1.5 * K1 * 10 ** -2.5 * 0.67 / 0.835, rel=1e-14)
    assert 110.0 < song < 112.0
    assert derived.tangential_stiffness(1234.5, K1, nu, dy) == 1234.5


def test_shear_and_hertz_moduli():
    assert derived.shear_modulus(2.5e9, 0.25) == pytest.approx(1e9, rel=1e-15)
    assert derived.hertz_effective_modulus(2e9, 0.0) == pytest.approx(1e9, rel=1e-15)
    assert derived.hertz_effective_modulus(1.5e9, 0.5) == pytest.approx(1e9, rel=1e-15)


@pytest.mark.parametrize("e", [0.3, 0.81, 0.99])
def test_hertz_damping_ratio_inverts_to_the_restitution(e):
    # beta = ln e / sqrt(ln^2 e + pi^2)  <=>  e = exp(pi beta / sqrt(1 - beta^2))
    beta = derived.hertz_damping_ratio(e)
    assert -1.0 < beta < 0.0
    assert math.exp(math.pi * beta / math.sqrt(1.0 - beta * beta)) == pytest.approx(e, rel=1e-13)


def test_hertz_damping_ratio_is_zero_when_elastic():
    assert derived.hertz_damping_ratio(1.0) == 0.0


def test_rayleigh_time_of_the_polystyrene_sphere():
    # the thesis spheres (Table 4.5): E = 1.28e9 Pa, nu = 0.33, rho = 990, d = 9 mm.
    # Rearranged: t_R = pi r sqrt(2 rho (1 + nu) / E) / (0.1631 nu + 0.8766)
    r, rho, E, nu = 4.5e-3, 990.0, 1.28e9, 0.33
    t = derived.rayleigh_time(r, rho, E, nu)
    assert t == pytest.approx(np.pi * r * np.sqrt(2.0 * rho * (1.0 + nu) / E) / (0.1631 * nu + 0.8766), rel=1e-14)
    assert 2.1e-5 < t < 2.3e-5          # by hand: 4.5e-3 pi * 1.43e-3 / 0.9304 = 2.18e-5 s


def _rk4(f, x, v, h):
    """One classical Runge-Kutta step of x' = v, v' = f(x)."""
    a1 = f(x)
    x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
    a2 = f(x2)
    x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
    a3 = f(x3)
    x4, v4 = x + h * v3, v + h * a3
    a4 = f(x4)
    return (x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4),
            v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))


def _walton_braun_drop(m, k1, k2, v0, steps=20000):
    """One body of mass m meeting a fixed wall at v0 > 0 on the Walton-Braun spring,
    integrated by RK4: the loading phase F = k1 d until the body stops, then the
    unloading line F = k2 (d - d0) until the force is gone.  Returns (t_load, t_unload, v_out)."""
    h = 0.5 * math.pi * math.sqrt(m / k1) / steps
    x, v, t = 0.0, v0, 0.0
    while True:
        xn, vn = _rk4(lambda d: -k1 * d / m, x, v, h)
        if vn <= 0.0:                        # stopped inside this step
            s = v / (v - vn)
            t_load, d_max = t + s * h, x + s * (xn - x)
            break
        x, v, t = xn, vn, t + h
    d0 = d_max * (1.0 - k1 / k2)
    h = 0.5 * math.pi * math.sqrt(m / k2) / steps
    x, v, t = d_max, 0.0, 0.0
    while True:
        xn, vn = _rk4(lambda d: -k2 * (d - d0) / m, x, v, h)
        if xn <= d0:                         # force back to zero inside this step
            s = (x - d0) / (x - xn)
            return t_load, t + s * h, -(v + s * (vn - v))
        x, v, t = xn, vn, t + h


@pytest.mark.parametrize("e", [E_TABLET, 0.4, 1.0])
def test_walton_braun_contact_time_against_the_integrated_spring(e):
    m, v0 = 420e-6, 1.5
    k2 = derived.unloading_stiffness(K1, e)
    t_load, t_unload, v_out = _walton_braun_drop(m, K1, k2, v0)
    assert t_load == pytest.approx(derived.loading_half_period(m, K1), rel=1e-6)
    assert t_unload == pytest.approx(derived.unloading_half_period(m, k2), rel=1e-6)
    assert t_load + t_unload == pytest.approx(derived.walton_braun_contact_time(m, K1, e), rel=1e-6)
    assert v_out / v0 == pytest.approx(e, rel=1e-6)


def _leapfrog_amplitude(m, k, dt, steps=400):
    x, v = 1.0, 0.0
    biggest = 0.0
    for _ in range(steps):
        v -= k / m * x * dt
        x += v * dt
        biggest = max(biggest, abs(x))
    return biggest


def test_critical_time_step_is_where_leapfrog_goes_unstable():
    m, k = 420e-6, K1
    dt_c = derived.critical_time_step(m, k)
    assert dt_c == pytest.approx(2.0 / math.sqrt(k / m), rel=1e-15)      # omega dt = 2
    assert _leapfrog_amplitude(m, k, 0.99 * dt_c) < 20.0
    assert _leapfrog_amplitude(m, k, 1.01 * dt_c) > 1e6


def test_dashpot_coefficient_is_the_disc_squeeze_film_at_its_equivalent_radius():
    # docs/physics.md §4: F = 3 pi mu a^4 v / (2 S^3), which Eq. 2.55 gives with R* = a^2/(2S)
    mu, a, s = 0.1, 5.25e-3, 1e-4
    c = derived.dashpot_coefficient(mu, a * a / (2.0 * s), s)
    assert c == pytest.approx(3.0 * math.pi * mu * a ** 4 / (2.0 * s ** 3), rel=1e-14)
    assert derived.dashpot_coefficient(0.1, 1e-3, 1e-4) == pytest.approx(0.006 * math.pi, rel=1e-14)


def test_dashpot_explicit_limit_is_where_explicit_euler_overshoots():
    m, c = 210e-6, 0.05
    dt = derived.dashpot_explicit_limit(m, c)
    assert dt == pytest.approx(2.0 * m / c, rel=1e-15)
    # v <- v (1 - c dt / m): the factor passes -1 at the limit
    assert abs(1.0 - c * 0.99 * dt / m) < 1.0 < abs(1.0 - c * 1.01 * dt / m)
    assert derived.dashpot_explicit_limit(m, 0.0) == math.inf


# -- the consumers take their values from derived.py ------------------------------------

def _tablets_on_floor(make_scene, **material):
    return load_scene(make_scene(
        run={"duration": 0.01, "dt": "auto", "output_interval": 0.001},
        material={"friction": 0.4, "restitution": 0.6, "poisson_ratio": 0.27} | material,
        particles=factories.TABLET_420MG, floor=factories.FLOOR,
        bodies=[{"position": [0.0, 0.0, 0.01]}, {"position": [0.0, 0.0, 0.02]}]))


class _Captured(Exception):
    pass


def _engine_params(monkeypatch, scene):
    """The parameters Simulation hands to the engine (the engine itself is not built)."""
    got = {}

    def capture(params):
        got.update(params)
        raise _Captured

    monkeypatch.setattr(simulation, "Engine", capture)
    with pytest.raises(_Captured):
        simulation.Simulation(scene)
    return got


@pytest.mark.parametrize("setting", ["mindlin", "song-eq-4.12", 777.0])
def test_walton_braun_scene_uses_derived_values(make_scene, monkeypatch, setting):
    scene = _tablets_on_floor(make_scene, tangential_stiffness=setting)
    mat = scene.material
    k1, e, nu = mat.loading_stiffness, mat.restitution, mat.poisson_ratio
    k2 = derived.unloading_stiffness(k1, e)
    k0 = derived.tangential_stiffness(setting, k1, nu, mat.plastic_limit)
    assert mat.unloading_stiffness == k2
    assert mat.tangential_stiffness_value() == k0
    assert mat.tangential_stiffness_value(1000.0) == derived.tangential_stiffness(setting, 1000.0, nu,
                                                                                  mat.plastic_limit)

    m, inertia = body_mass_properties(scene)
    w_n, w_t = lever_terms(scene.particles.geometry, inertia)
    m_pair = 1.0 / (2 * (1.0 / m + w_n))
    assert w_n > 0.0                     # a tablet: the lever arm lowers m_eff
    assert contact_time(scene)[0] == derived.walton_braun_contact_time(m_pair, k1, e)

    limits = {lim.interaction: lim.dt_critical for lim in check_scene(scene).limits}
    assert limits["tablet-tablet normal"] == derived.critical_time_step(m_pair, k2)
    assert limits["tablet-wall normal"] == derived.critical_time_step(1.0 / (1.0 / m + w_n), k2)
    assert limits["tablet-tablet tangential"] == derived.critical_time_step(1.0 / (2 * (1.0 / m + w_t)), k0)

    params = _engine_params(monkeypatch, scene)
    assert params["normal"] == {"model": "walton-braun", "k1": k1, "k2": k2}
    if setting == "mindlin":
        assert params["pair_tangent"]["k0_factor"] == derived.mindlin_ratio(nu)
        assert "K0" not in params["pair_tangent"]
    else:
        assert params["pair_tangent"]["K0"] == k0


def test_hertz_scene_uses_derived_values(make_scene, monkeypatch):
    scene = load_scene(make_scene(
        run={"duration": 0.01, "dt": "auto", "output_interval": 0.001},
        material={"density": 990.0, "poisson_ratio": 0.33, "friction": 0.5, "restitution": 0.81,
                  "normal_model": "hertz", "youngs_modulus": 1.28e9},
        particles=factories.sphere(0.009), floor=factories.FLOOR,
        bodies=[{"position": [0.0, 0.0, 0.01]}, {"position": [0.0, 0.0, 0.02]}]))
    mat = scene.material
    t_r = derived.rayleigh_time(0.0045, 990.0, 1.28e9, 0.33)
    assert contact_time(scene)[0] == t_r
    hertz = [lim.dt_critical for lim in check_scene(scene).limits if lim.interaction.endswith("Hertz")]
    assert hertz == [t_r, t_r]                  # sphere-sphere and sphere-wall
    normal = _engine_params(monkeypatch, scene)["normal"]
    assert normal["e_star"] == derived.hertz_effective_modulus(mat.youngs_modulus, mat.poisson_ratio)
    assert normal["beta"] == derived.hertz_damping_ratio(mat.restitution)


def test_liquid_dashpot_uses_derived_values():
    scene = load_scene(factories.scene_path("wet_drop.toml"))
    liq = scene.liquid
    ls = liquid_stiffness(scene)
    r2 = scene.particles.geometry.cap_radius
    assert ls.where == "cap-cap" and ls.r_star == r2 / 2.0    # tablet on a fixed tablet: m_eff = m
    assert ls.c == derived.dashpot_coefficient(liq.viscosity, r2 / 2.0, liq.limiting_separation_value)
    assert ls.explicit_limit == derived.dashpot_explicit_limit(ls.m_eff, ls.c)
    dashpot = [lim for lim in check_scene(scene).limits if lim.interaction.startswith("liquid dashpot")]
    assert [lim.dt_critical for lim in dashpot] == [ls.explicit_limit]
    assert not dashpot[0].binds
