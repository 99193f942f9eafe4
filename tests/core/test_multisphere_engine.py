"""Multi-sphere tablets in the engine (particles.shape = "multisphere"): the scene keys,
the clump kernels (members as sub-particles, forces on the parent body), and runs whose
outcome is known: a flat drop rebounds with the law's restitution and no spin, a free
clump-clump collision conserves momentum, Table 4.3 case A at X = 0 gives no spin, and a
small drum run stays finite without interpenetration."""
import math

import numpy as np
import pytest

from factories import FLOOR, TABLET_420MG, scene_toml, sphere
from pancoat.core.multisphere import place, tablet_mass_properties
from pancoat.core.scene import SceneError, load_scene
from pancoat.core.shapes import TabletGeometry
from pancoat.core.simulation import Simulation, body_mass_properties
from pancoat.core.stability import check_scene

L1, L2, L3 = 3.3e-3, 5.1e-3, 10.5e-3           # the 420 mg tablet: TABLET_420MG
TABLET_KEYS = {k: v for k, v in TABLET_420MG.items() if k != "shape"}


def particles(n=10, **keys):
    """A [particles] table of the 420 mg tablet as a clump of n spheres."""
    return {"shape": "multisphere", "spheres": n} | TABLET_KEYS | keys


def bodies_scene(n, bodies, *, gravity=(0, 0, 0), friction=0.4, floor=False, duration=3e-3, dt=1e-6, **keys):
    return load_scene(scene_toml(gravity=list(gravity),
                                 run={"duration": duration, "dt": dt, "output_interval": duration},
                                 material={"friction": friction}, particles=particles(n, **keys),
                                 floor=FLOOR if floor else None, bodies=bodies))


def scene_error(text):
    with pytest.raises(SceneError) as info:
        load_scene(text)
    assert "\n" not in str(info.value)
    return info.value


# ------------------------------------------------------------------------- scene keys
def test_spheres_only_with_multisphere():
    err = scene_error(scene_toml(particles={"shape": "tablet", "spheres": 10} | TABLET_KEYS))
    assert err.key == "particles.spheres"
    err = scene_error(scene_toml(particles=sphere(0.005) | {"mass_properties": "members"}))
    assert err.key == "particles.mass_properties"


def test_multisphere_needs_a_valid_sphere_count():
    err = scene_error(scene_toml(particles={"shape": "multisphere"} | TABLET_KEYS))
    assert err.key == "particles.spheres" and "required" in str(err)
    assert scene_error(scene_toml(particles=particles(0))).key == "particles.spheres"
    assert scene_error(scene_toml(particles=particles("ten"))).key == "particles.spheres"
    assert scene_error(scene_toml(particles=particles(10, mass_properties="exact"))).key == "particles.mass_properties"


def test_multisphere_refuses_hertz_and_liquid():
    assert scene_error(scene_toml(particles=particles(10), material={"normal_model": "hertz", "youngs_modulus": 1e7})
                       ).key == "material.normal_model"
    assert scene_error(scene_toml(particles=particles(10), liquid={"viscosity": 0.05, "surface_tension": 0.02,
                                                                   "bridge_volume_ratio": 0.01})).key == "liquid"


def test_mass_properties_tablet_by_default_or_members():
    g = TabletGeometry(L1, L2, L3)
    base = bodies_scene(26, [dict(position=[0, 0, 0])])
    m, inertia = body_mass_properties(base)
    tm, ti = tablet_mass_properties(g, base.material.density)
    assert m == pytest.approx(tm) and inertia == pytest.approx(ti)
    mem = bodies_scene(26, [dict(position=[0, 0, 0])], mass_properties="members")
    ms = place(g, 26)
    m2, i2 = body_mass_properties(mem)
    assert m2 == pytest.approx(ms.mass(1100.0)) and m2 < 0.5 * tm     # fill 0.35
    assert Simulation(mem).state["mass"][0] == pytest.approx(m2)
    # the resolved scene reads back equal
    assert load_scene(mem.to_toml()) == mem


def test_check_counts_members_landing_together():
    # 66 members of the Table 4.1 tablet: two layers of 33; landing flat puts the 33
    # springs in parallel, so the critical step is sqrt(33) shorter, with no lever arm
    sc = bodies_scene(66, [dict(position=[0, 0, 0.003], velocity=[0, 0, -1])], floor=True, dt=1e-6)
    chk = check_scene(sc)
    flat = [lim for lim in chk.limits if "members at once" in lim.interaction]
    assert len(flat) == 1 and flat[0].interaction.startswith("multisphere-wall normal, 33 members")
    m, _ = body_mass_properties(sc)
    k2 = sc.material.unloading_stiffness
    assert flat[0].dt_critical == pytest.approx(2 * math.sqrt(m / (33 * k2)))
    assert chk.binding is flat[0] and chk.stable
    # dt = "auto" stays well inside it
    auto = check_scene(bodies_scene(66, [dict(position=[0, 0, 0.003])], floor=True, dt="auto"))
    assert auto.stable and auto.margin > 4


# ------------------------------------------------------------------------- engine
def test_member_list_leaves_out_own_body_and_matches_brute_force():
    pos = [[0, 0, 0], [0.009, 0.001, 0.002], [0.0, 0.0105, 0.0], [0.02, 0.02, 0.02]]
    sc = bodies_scene(26, [dict(position=p) for p in pos])
    sim = Simulation(sc)
    i, j = sim.engine.neighbour_pairs()
    m = sim.engine.member_positions()
    per = 26
    assert np.all(i // per != j // per)
    cut = sim.engine.cutoff
    want = {(a, b) for a in range(len(m)) for b in range(a + 1, len(m))
            if a // per != b // per and np.linalg.norm(m[a] - m[b]) < cut}
    assert set(zip(i.tolist(), j.tolist())) == want and len(want) > 0


@pytest.mark.parametrize("n", [10, 66])
def test_flat_drop_rebounds_with_the_law_restitution_and_no_spin(n):
    # members of the bottom layer land together: the clump rebounds like one contact
    # with k1 and k2 = k1/e^2 (docs/physics.md, multi-sphere tablets), so v_out/v_in = e = 0.707
    ms = place(TabletGeometry(L1, L2, L3), n)
    z0 = -float(ms.centres[:, 2].min()) + ms.radius + 1e-5
    sc = bodies_scene(n, [dict(position=[0, 0, z0], velocity=[0, 0, -1.0])], floor=True)
    sim = Simulation(sc)
    sim.run(3000)
    assert int(np.sum(sim.counts())) == 0            # rebounded and clear of the floor
    v, w = sim.state["velocity"][0], sim.state["omega_world"][0]
    assert v[2] / 1.0 == pytest.approx(0.707, rel=0.02)
    assert abs(v[0]) + abs(v[1]) < 1e-9
    assert np.linalg.norm(w) < 1e-8


def test_free_clump_collision_conserves_momentum():
    # oblique, off-centre and with friction, so both bodies pick up spin
    bodies = [dict(position=[0, 0, 0], velocity=[0.5, 0, 0], angular_velocity=[0, 3, 0]),
              dict(position=[0.0105, 0.003, 0.002], velocity=[-0.4, 0.1, 0],
                   orientation={"axis": [1, 1, 0], "angle_deg": 35})]
    sc = bodies_scene(26, bodies, duration=4e-3)
    sim = Simulation(sc)
    m = sim.state["mass"][:, None]
    p0 = np.sum(m * sim.state["velocity"], axis=0)
    w0 = sim.state["omega_world"].copy()
    touched = 0
    for _ in range(4000):
        sim.run(1)
        touched += int(np.sum(sim.counts()) > 0)
    assert touched > 20 and int(np.sum(sim.counts())) == 0
    p1 = np.sum(m * sim.state["velocity"], axis=0)
    assert np.allclose(p1, p0, rtol=0, atol=1e-12 * float(np.linalg.norm(p0)) + 1e-15)
    assert np.linalg.norm(sim.state["omega_world"] - w0) > 1.0     # the contact torqued them


def test_case_a_centre_drop_gives_no_spin():
    # Table 4.3 case A at X = 0: a clump falls flat onto an identical fixed clump
    from app.validate import DROP, G
    ms = place(TabletGeometry(L1, L2, L3), 10)
    gap = 2.0 * (-float(ms.centres[:, 2].min()) + ms.radius) + 2e-5
    v = math.sqrt(2 * G * DROP)
    sc = bodies_scene(10, [dict(position=[0, 0, 0], fixed=True),
                           dict(position=[0, 0, gap], velocity=[0, 0, -v])],
                      gravity=(0, 0, -9.81), duration=2e-3)
    sim = Simulation(sc)
    sim.run(2000)
    assert int(np.sum(sim.counts())) == 0
    assert sim.state["velocity"][1, 2] > 0.5 * 0.707 * v       # it rebounded
    assert np.linalg.norm(sim.state["omega_world"][1]) < 1e-8


def test_small_drum_run_stays_finite_without_interpenetration():
    text = scene_toml(particles=particles(10, count=30),
                      drum={"diameter": 0.08, "width": 0.03, "speed_rpm": 30, "settle_time": 0.1},
                      run={"duration": 0.1, "output_interval": 0.01})
    sim = Simulation(load_scene(text))
    sim.run(int(round(sim.total_duration / sim.dt)))          # raises NumericalFailure on trouble
    st = sim.state
    assert np.all(np.isfinite(st["position"])) and np.all(np.isfinite(st["velocity"]))
    assert sim.engine.max_depth() < sim.engine.depth_limit
    m = sim.engine.member_positions().reshape(30, 10, 3)
    r = sim.scene.particles.clump().radius
    d = np.linalg.norm(m[:, None, :, None, :] - m[None, :, None, :, :], axis=-1)
    d[np.arange(30), np.arange(30)] = np.inf
    assert d.min() > 2 * r - sim.engine.depth_limit
    # the bed lies in the lower drum and moves with it
    assert np.all(np.hypot(st["position"][:, 0], st["position"][:, 2]) < 0.04)
    assert float(np.mean(st["position"][:, 2])) < 0.0
    assert sim.counts()[1] > 0                                 # members touch the drum
