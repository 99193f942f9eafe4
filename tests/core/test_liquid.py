"""Liquid bridges (docs/physics.md): what the model and its integration guarantee."""
import math

import numpy as np
import pytest

from factories import FLOOR, TABLET_420MG, TABLET_8MM, scene_toml, sphere
from pancoat.core.scene import SceneError, load_scene
from pancoat.core.simulation import Simulation

L1, L2, L3 = 3.3e-3, 5.1e-3, 10.5e-3           # the 420 mg tablet: TABLET_420MG
TABLET = scene_toml(particles=TABLET_420MG)
LIQ = scene_toml(liquid={"viscosity": 0.1, "surface_tension": 0.021, "bridge_volume_ratio": 1.1e-4})


def liquid(viscosity, surface_tension, s_c=1e-3, **keys):
    """A [liquid] table with Table 4.4's bridge volume."""
    return {"viscosity": viscosity, "surface_tension": surface_tension, "bridge_volume_ratio": 1.1e-4,
            "limiting_separation": s_c} | keys


def pair_scene(wet=None, dt="auto", z=L2 + 2e-5, v=(0.0, 0.0, -1.5), offset=0.0, material=None,
               gravity=(0, 0, -9.81), floor=False, tilt=0.0):
    """A tablet over a fixed one (cap above cap), moving at v; ``wet`` a [liquid] table or None."""
    return load_scene(scene_toml(
        gravity=gravity, run={"duration": 1.0, "dt": dt, "output_interval": 0.01}, material=material or {},
        particles=TABLET_420MG, floor={"point": [0, 0, -0.01], "normal": [0, 0, 1]} if floor else None,
        liquid=wet,
        bodies=[{"position": [0, 0, 0], "fixed": True},
                {"position": [0, offset, z], "velocity": list(v), "orientation": {"axis": [1, 0, 0], "angle_deg": tilt}}]))


# ------------------------------------------------------------------------ scene keys
@pytest.mark.parametrize("body, key, fragment", [
    ("viscosity = -0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 1e-4", "liquid.viscosity", ">= 0"),
    ("viscosity = 0.1\nbridge_volume_ratio = 1e-4", "liquid.surface_tension", "required"),
    ("viscosity = 0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 0", "liquid.bridge_volume_ratio", "(0, 0.5]"),
    ("viscosity = 0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 1e-4\ncontact_angle_deg = 90",
     "liquid.contact_angle_deg", "< 90"),
    ("viscosity = 0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 1e-4\nlimiting_separation = \"fit\"",
     "liquid.limiting_separation", '"auto" or a number > 0'),
    ("viscosity = 0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 1e-4\nrupture_distance = -1e-3",
     "liquid.rupture_distance", "> 0"),
    ("viscosity = 0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 1e-4\nrupture_distance = 0.05",
     "liquid.rupture_distance", "bounding diameter"),
    ("viscosity = 0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 1e-4\nwet_walls = \"yes\"",
     "liquid.wet_walls", "true or false"),
    ("viscosity = 0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 1e-4\nviscosity_cp = 100",
     "liquid.viscosity_cp", "unknown key"),
])
def test_bad_liquid_keys_are_one_line_errors_naming_the_key(body, key, fragment):
    with pytest.raises(SceneError) as e:
        load_scene(TABLET + "[liquid]\n" + body + "\n")
    assert e.value.key == key
    assert fragment in str(e.value)
    assert "\n" not in str(e.value)


def test_auto_limiting_separation_is_the_fig_4_25_line_and_warns_outside_it():
    s = load_scene(TABLET + LIQ)
    assert s.liquid.limiting_separation_value == pytest.approx((0.00588 * 100 + 0.484) * 1e-3, rel=2e-3)
    assert s.liquid.limiting_separation_source == "Fig. 4.25 fit" and not s.liquid.warnings()
    wet = load_scene(TABLET + LIQ.replace("viscosity = 0.1", "viscosity = 30.96"))
    assert "extrapolated" in wet.liquid.limiting_separation_source
    assert "liquid.limiting_separation" in wet.liquid.warnings()[0]
    # rupture "auto" = (1 + theta/2) V^(1/3)
    v = 1.1e-4 * s.particles.geometry.volume
    assert s.liquid.rupture_distance_value(s.particles.geometry.volume) == pytest.approx(v ** (1 / 3))
    assert load_scene(s.to_toml()) == s


# ------------------------------------------------------------------ stage selection
def test_dry_scene_never_runs_or_allocates_the_liquid_stage():
    sim = Simulation(pair_scene())
    sim.run(2000)                            # through the contact
    eng = sim.engine
    assert not eng.liquid_on and eng.liquid_stage_runs == 0 and eng.liquid_capacity == 0
    assert eng.bridge_count() == (0, 0) and eng.bridge_dissipation == 0.0
    assert eng.cutoff == pytest.approx(2 * sim.scene.particles.geometry.bounding_radius + sim.skin)
    assert "liquid bridges" in sim.explain().split("not run:")[1]
    wet = Simulation(pair_scene(liquid(0.1, 0.021)))
    wet.run(2000)
    assert wet.engine.liquid_on and wet.engine.liquid_stage_runs == 2000
    assert wet.engine.cutoff > eng.cutoff    # the list reaches the rupture gap
    stages, not_run = wet.explain().split("not run:")
    assert "liquid bridges" in stages and "liquid" not in not_run


def _state(sim):
    return {k: v.copy() for k, v in sim.state.items()}


@pytest.mark.parametrize("wet_walls", [False, True])
def test_zero_viscosity_and_surface_tension_is_the_dry_run_bit_for_bit(wet_walls):
    """Liquid code running with mu = gamma = 0 adds exactly nothing: oblique, spinning
    impact with friction, tilted, then onto a floor."""
    kw = dict(v=(0.2, 0.1, -1.2), offset=2e-3, tilt=8.0, floor=True)
    dry = Simulation(pair_scene(**kw))
    wet = Simulation(pair_scene(liquid(0.0, 0.0, wet_walls=wet_walls), **kw))
    for _ in range(30):
        dry.run(200)
        wet.run(200)
    assert wet.engine.liquid_stage_runs == 6000
    assert wet.engine.bridge_count()[0] + wet.engine.bridge_count()[1] >= 0
    a, b = _state(dry), _state(wet)
    for k in a:
        assert np.array_equal(a[k], b[k]), k


# ------------------------------------------------------------------------ energy
def test_bridge_dissipation_never_negative_and_closes_the_energy_balance():
    """Elastic (e = 1), frictionless tablets: all energy lost is the bridges'."""
    sim = Simulation(pair_scene(liquid(0.05, 0.021, 1e-4), material={"restitution": 1.0, "friction": 0.0},
                                v=(0.0, 0.0, -0.8)))
    e0 = sum(sim.energy())
    last = 0.0
    seen_bridge = False
    for _ in range(400):
        sim.run(10)
        d = sim.engine.bridge_dissipation
        assert d >= last - 1e-12 * e0        # never gives energy back
        last = d
        seen_bridge |= sim.engine.bridge_count()[0] > 0
    assert seen_bridge and sim.engine.bridge_count()[0] == 0 and int(sum(sim.counts())) == 0
    e1 = sum(sim.energy())
    assert d > 0.05 * e0                     # the bridge took a real share
    assert e1 + d == pytest.approx(e0, rel=2e-3)


# ------------------------------------------------------------------------ stiffness
def _rupture_time(viscosity, s_c, g_up, dt):
    """Tablet resting on a fixed one (just touching) pulled off by an upward body force
    g_up: the bridge's viscous creep sets when it breaks."""
    sim = Simulation(pair_scene(liquid(viscosity, 0.0, s_c), dt=dt, z=L2 - 1e-9, v=(0.0, 0.0, 0.0),
                                gravity=[0, 0, g_up]))
    vmax, dmax = 0.0, 0.0
    chunk = 200
    while True:
        sim.run(chunk)
        vz = sim.state["velocity"][1]
        assert np.all(np.isfinite(sim.state["position"])) and np.all(np.isfinite(vz))
        dmax = max(dmax, sim.engine.max_depth())
        if sim.engine.bridge_count()[0] == 0:
            return sim.time, vmax, dmax, sim
        vmax = max(vmax, float(np.linalg.norm(vz)))   # while bridged
        if sim.time > 5.0:
            raise AssertionError("the bridge never broke")


def _creep_closed_form(sim, viscosity, s_c, g_up):
    """Overdamped creep (m/c << the creep time): F = c(S) dS/dt with c = 6 pi mu R*^2 / max(S, S_c):
    t = tau (1 + ln(S_r/S_c)), tau = 6 pi mu R*^2 / F, R* = R2/2 (cap apex on cap apex)."""
    geom = sim.scene.particles.geometry
    r_star = geom.cap_radius / 2
    f = geom.mass(1100.0) * g_up
    s_r = sim.scene.liquid.rupture_distance_value(geom.volume)
    tau = 6 * math.pi * viscosity * r_star ** 2 / f
    return tau * (1 + math.log(s_r / s_c))


# (2000 cP also runs at dt/10: ~30 s)
@pytest.mark.parametrize("viscosity, g_up", [pytest.param(2.0, 16 * 9.81, marks=pytest.mark.slow), (30.96, 100 * 9.81)])
def test_stiff_dashpot_creeps_at_the_true_rate_at_dt_auto(viscosity, g_up):
    """2000 cP and Fig. 4.26's 30,960 cP at S_c = 10 um: c dt/m_eff at dt = auto is ~1.4 and ~20
    (explicit steps diverge above 2).  The run stays finite and bounded and the bridge
    breaks when the creep law says, at dt = auto and at dt/10 alike: a splitting that
    simply stopped the relative motion each step would creep c dt/m_eff times too fast."""
    s_c = 1e-5
    probe = Simulation(pair_scene(liquid(viscosity, 0.0, s_c)))
    t_auto, vmax, dmax, sim = _rupture_time(viscosity, s_c, g_up, "auto")
    lam = 6 * math.pi * viscosity * (sim.scene.particles.geometry.cap_radius / 2) ** 2 / s_c * sim.dt \
        / sim.scene.particles.geometry.mass(1100.0)
    assert lam > (1.0 if viscosity < 10 else 20.0)
    t_exact = _creep_closed_form(sim, viscosity, s_c, g_up)
    assert t_auto == pytest.approx(t_exact, rel=0.02)
    assert dmax < 1e-6                       # never pressed into the other tablet
    # bridged, the creep never outruns its law at the rupture gap, F S_r / (6 pi mu R*^2)
    assert vmax < 1.05 * 0.348e-3 * g_up * sim.scene.particles.geometry.mass(1100.0) / (
        6 * math.pi * viscosity * (sim.scene.particles.geometry.cap_radius / 2) ** 2)
    if viscosity < 10:
        t_fine, _, _, _ = _rupture_time(viscosity, s_c, g_up, sim.dt / 10)
        assert t_auto == pytest.approx(t_fine, rel=0.02)
    assert probe.engine.liquid_on


@pytest.mark.parametrize("viscosity", [1.0, 30.96])
def test_stiff_impact_sticks_for_the_right_reason_and_stays_bounded(viscosity):
    """A 12 cm drop with S_c = 10 um: the dashpot stops the approach within u m/c (a few um),
    the tablet stays bridged, nothing blows up, and energy only goes."""
    sim = Simulation(pair_scene(liquid(viscosity, 0.00725, 1e-5), v=(0.0, 0.0, -1.534)))
    e0 = sum(sim.energy())
    for _ in range(100):
        sim.run(50)
        assert np.all(np.isfinite(sim.state["velocity"]))
        assert sum(sim.energy()) <= e0 * (1 + 1e-9)
        assert np.linalg.norm(sim.state["velocity"][1]) <= 1.54
    assert sim.engine.bridge_count()[0] == 1
    assert sim.engine.max_depth() < 2e-5
    assert abs(sim.state["velocity"][1, 2]) < 1e-3
    assert sim.engine.bridge_dissipation == pytest.approx(e0 - sum(sim.energy()), rel=0.05)


def test_many_stiff_bridges_on_one_body_stay_stable():
    """A stack of three tablets on a wetted floor at 30,960 cP, S_c = 10 um: the middle
    and bottom tablets carry two bridges each (mass split), explicit steps would diverge
    40-fold; kinetic + potential energy may only fall."""
    text = scene_toml(gravity=[0, 0, -9.81], run={"duration": 1.0, "output_interval": 0.01},
                      particles=TABLET_420MG, floor=FLOOR, liquid=liquid(30.96, 0.021, 1e-5, wet_walls=True),
                      bodies=[{"position": [0, 0, L2 / 2 + k * (L2 + 1e-5) + 1e-6], "velocity": [0, 0, -0.3 * k]}
                              for k in range(3)])
    sim = Simulation(load_scene(text))
    e0 = sum(sim.energy())
    for _ in range(60):
        sim.run(100)
        assert np.all(np.isfinite(sim.state["velocity"]))
        assert sum(sim.energy()) <= e0 * (1 + 1e-9)
    assert sim.energy()[0] < 1e-6 * e0
    pp, pw = sim.engine.bridge_count()
    assert pp == 2 and pw == 1


def test_bridges_survive_neighbour_list_rebuilds_and_growth_bit_for_bit(monkeypatch):
    """Bridge state is carried across rebuilds like the dry history: forcing extra
    rebuilds, or starting with a list far too small (grown mid-run), must not change
    the trajectory of a wet, settling bed."""
    text = scene_toml(run={"duration": 1.0}, particles=TABLET_8MM | {"count": 40},
                      drum={"diameter": 0.06, "width": 0.03, "speed_rpm": 20},
                      liquid=liquid(0.2, 0.021, 1e-4, wet_walls=True))

    def run(extra_rebuilds=False):
        sim = Simulation(load_scene(text))
        bridged = 0
        for _ in range(40):
            sim.run(500)
            if extra_rebuilds:
                sim.engine.neighbour_pairs()
            bridged = max(bridged, sum(sim.engine.bridge_count()))
        return sim, bridged

    ref, bridged = run()
    assert bridged > 10
    forced, _ = run(extra_rebuilds=True)
    monkeypatch.setattr(Simulation, "PAIRS_PER_PARTICLE", 0)     # start at 16 pairs
    small, _ = run()
    assert small.engine.capacity > 16 and small.engine.capacity < ref.engine.capacity
    assert forced.engine.rebuilds > ref.engine.rebuilds
    for sim in (forced, small):
        assert sim.engine.bridge_count() == ref.engine.bridge_count()
        for k in ("position", "orientation", "velocity", "omega_world"):
            assert np.array_equal(ref.state[k], sim.state[k]), k


def _sphere_pair(wet=None, threads=1):
    return load_scene(scene_toml(run={"duration": 1.0, "threads": threads}, particles=sphere(0.008), floor=FLOOR,
                                 liquid=wet, bodies=[{"position": [0, 0, 0.0041], "velocity": [0, 0, -0.5]},
                                                     {"position": [0.001, 0, 0.0125], "velocity": [0, 0, -1.0]}]))


def test_spheres_zero_liquid_is_dry_and_threads_agree():
    dry = Simulation(_sphere_pair())
    zero = Simulation(_sphere_pair(liquid(0.0, 0.0, 1e-4, wet_walls=True)))
    wet1 = Simulation(_sphere_pair(liquid(0.1, 0.021, 1e-4, wet_walls=True)))
    wet2 = Simulation(_sphere_pair(liquid(0.1, 0.021, 1e-4, wet_walls=True), threads=2))
    for sim in (dry, zero, wet1, wet2):
        sim.run(3000)
    for k in ("position", "velocity", "omega_world"):
        assert np.array_equal(dry.state[k], zero.state[k]), k
        assert np.allclose(wet1.state[k], wet2.state[k], rtol=1e-9, atol=1e-12), k
    assert wet1.engine.bridge_dissipation > 0.0
    assert wet1.engine.bridge_dissipation == pytest.approx(wet2.engine.bridge_dissipation, rel=1e-9)
    assert not np.allclose(dry.state["velocity"], wet1.state["velocity"])
