"""Start poses: bodies may start touching the walls and each other, as in a settled bed.

The loader measures each [[body]] with the engine's own kernels (core/overlaps.py) and
refuses only an overlap deeper than the guard's limit (10 % of the particle size), or a
centre outside the drum.  The guard counts what the start overlaps' springs release as a
source (docs/numerics.md "Start overlaps"): two bodies pushed apart from a start overlap
gain what the normal law releases, and the guard does not call that instability.
"""
import math

import numpy as np
import pytest

from factories import FLOOR, TABLET_420MG, pancoat, scene_toml, sphere
from pancoat.core import derived, overlaps
from pancoat.core.contact import _probe
from pancoat.core.scene import SceneError, load_scene
from pancoat.core.shapes import TabletGeometry
from pancoat.core.simulation import NumericalFailure, Simulation

R = 0.145                                        # the 29 cm pan
DRUM = {"diameter": 2 * R, "width": 0.105, "speed_rpm": 0.0, "settle_time": 0.0}
L2 = TABLET_420MG["center_thickness"]
TABLET = TabletGeometry(TABLET_420MG["edge_thickness"], L2, TABLET_420MG["diameter"])
LIMIT = overlaps.OVERLAP_LIMIT * TABLET.guard_size          # 0.51 mm
CAPSULE = {"shape": "capsule", "diameter": 0.006, "length": 0.014}
CLUMP = TABLET_420MG | {"shape": "multisphere", "spheres": 26}
#: about the weight's overlap on the wall, m g / k1 (a settled bed's)
SETTLED = 1.4e-7


def quarter_turn_x():
    return {"axis": [1, 0, 0], "angle_deg": 90.0}


# (particles, body at the bottom of the drum touching its wall), each refused before:
# its bounding ball (R1 = 5.45 mm for the tablet) left the drum
AGAINST_THE_WALL = {
    "tablet flat, centre R - L2/2": (TABLET_420MG, {"position": [0.0, 0.0, -(R - L2 / 2)]}),
    "tablet flat, settled": (TABLET_420MG, {"position": [0.0, 0.0, -(R - L2 / 2 + SETTLED)]}),
    "sphere, centre R - r": (sphere(0.008), {"position": [0.0, 0.0, -(R - 0.004 + SETTLED)]}),
    "capsule along y, centre R - r": (CAPSULE, {"position": [0.0, 0.0, -(R - 0.003 + SETTLED)],
                                                 "orientation": quarter_turn_x()}),
    "multi-sphere tablet flat": (CLUMP, None),
}


def clump_on_the_drum_wall():
    """The flat clump lowered until its first member touches the drum wall (SETTLED deep)."""
    clump = load_scene(scene_toml(particles=CLUMP)).particles.body_shape.clump
    x, z = clump.centres[:, 0], clump.centres[:, 2]
    h = np.min(np.sqrt((R - clump.radius + SETTLED) ** 2 - x ** 2) + z)
    return {"position": [0.0, 0.0, -float(h)]}


@pytest.mark.parametrize("case", AGAINST_THE_WALL)
def test_a_body_touching_the_drum_wall_loads_and_rests(case):
    particles, body = AGAINST_THE_WALL[case]
    body = body or clump_on_the_drum_wall()
    scene = load_scene(scene_toml(run={"duration": 0.02, "output_interval": 0.01}, particles=particles,
                                  drum=DRUM, bodies=[body]))
    rb = scene.particles.geometry.bounding_radius
    assert math.hypot(*body["position"]) > R - rb               # the old bounding-ball rule refused it
    sim = Simulation(scene)
    assert sim.start_overlaps.max_depth <= 2 * SETTLED          # touching, not pressed in
    if "settled" in case or "centre R - r" in case or "multi" in case:
        assert len(sim.start_overlaps) >= 1
    x0 = sim.state["position"].copy()
    sim.run(int(round(0.02 / sim.dt)))                          # no guard stop
    size = scene.particles.geometry.guard_size
    assert np.max(np.linalg.norm(sim.state["position"] - x0, axis=1)) < 0.01 * size
    assert np.max(np.linalg.norm(sim.state["velocity"], axis=1)) < 0.02


def test_a_settled_column_against_the_floor_and_the_end_wall_loads():
    """Tablets stacked cap on cap on the floor, the column against an end wall: every
    contact found, none refused."""
    half_w = 0.02
    x_wall = half_w - TABLET.bounding_radius + SETTLED          # the band's equator on the end wall
    bodies = [{"position": [0.0, x_wall, L2 / 2 - SETTLED + k * (L2 - SETTLED)]} for k in range(4)]
    scene = load_scene(scene_toml(particles=TABLET_420MG, floor=FLOOR,
                                  drum={"diameter": 0.29, "width": 2 * half_w}, bodies=bodies))
    sim = Simulation(scene)
    ov = sim.start_overlaps
    labels = sorted(ov.names(k)[1] for k in range(len(ov)))
    assert labels.count("the end wall +y") == 4 and labels.count("the floor") == 1
    assert sum(lab.startswith("body[") for lab in labels) == 3
    assert np.all(ov.depth < 2 * SETTLED)


@pytest.mark.parametrize("particles, body, says", [
    # flat on the wall 0.6 mm deeper than touching: the apex 0.6 mm into it, limit 0.51 mm
    (TABLET_420MG, {"position": [0.0, 0.0, -(R - L2 / 2 + 0.0006)]}, "reaches 0.6 mm into the drum wall"),
    (sphere(0.008), {"position": [0.0, 0.0, -(R - 0.004 + 0.001)]}, "reaches 1 mm into the drum wall"),
    (CAPSULE, {"position": [0.0, 0.0, -(R - 0.003 + 0.001)], "orientation": quarter_turn_x()},
     "reaches 1 mm into the drum wall"),
    (TABLET_420MG, {"position": [0.0, 0.0, -(R + 0.0001)]}, "must lie inside the drum"),
])
def test_deeper_than_the_limit_or_outside_is_refused(particles, body, says):
    text = scene_toml(particles=particles, drum=DRUM, bodies=[{"position": [0.0, 0.0, 0.0]}, body])
    with pytest.raises(SceneError) as err:
        load_scene(text)
    line = str(err.value)
    assert err.value.key == "body[1].position" and says in line, line
    if "reaches" in line:
        limit = overlaps.OVERLAP_LIMIT * load_scene(scene_toml(particles=particles)).particles.geometry.guard_size
        assert f"deeper than the limit {limit * 1e3:.4g} mm" in line


def test_the_cli_refuses_a_deep_pose_with_exit_2(make_scene):
    path = make_scene(particles=TABLET_420MG, drum=DRUM,
                      bodies=[{"position": [0.0, 0.0, -(R - L2 / 2 + 0.0006)]}])
    out = path.with_suffix(".h5")
    for args in (["check", str(path)], ["run", str(path), "-o", str(out)]):
        r = pancoat(*args)
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().startswith("scene error: body[0].position")
        assert "reaches 0.6 mm into the drum wall, deeper than the limit 0.51 mm" in r.stderr
    assert not out.exists()


def test_two_bodies_deeper_than_the_limit_are_refused_by_their_exact_depth():
    """Side by side, band on band, 0.6 mm deep (limit 0.51 mm): the centres are 10.3 mm
    apart, far more than 90 % of the size, so only the exact depth tells; 0.4 mm loads."""
    def two(depth):
        return scene_toml(particles=TABLET_420MG, bodies=[{"position": [0, 0, 0]},
                                                          {"position": [2 * TABLET.bounding_radius - depth, 0, 0]}])

    with pytest.raises(SceneError) as err:
        load_scene(two(0.0006))
    assert err.value.key == "body[1].position"
    assert "body[1] and body[0] overlap by 0.6 mm" in str(err.value) and "limit 0.51 mm" in str(err.value)
    assert Simulation(load_scene(two(0.0004))).start_overlaps.max_depth == pytest.approx(0.0004, rel=1e-6)


def test_a_clump_is_checked_by_its_members():
    """Multi-sphere tablets: the member spheres' depth against the guard's limit (at most
    one member radius)."""
    scene = load_scene(scene_toml(particles=CLUMP))
    body = scene.particles.body_shape
    limit = body.depth_limit(overlaps.OVERLAP_LIMIT)
    low = float(np.min(body.clump.centres[:, 2])) - body.clump.radius     # the lowest member's bottom
    for depth, ok in ((0.5 * limit, True), (1.3 * limit, False)):
        text = scene_toml(particles=CLUMP, floor=FLOOR, bodies=[{"position": [0, 0, -low - depth]}])
        if ok:
            sim = Simulation(load_scene(text))
            assert sim.start_overlaps.max_depth == pytest.approx(depth, rel=1e-9)
        else:
            with pytest.raises(SceneError, match=r"body\[0\] reaches .* into the floor"):
                load_scene(text)


# ------------------------------------------------------------------ energy of the start
def run_until_apart(sim, chunk=50):
    """Step until no contact is left, then one more chunk (the bodies fly free)."""
    for _ in range(2000):
        sim.run(chunk)
        if sim.counts().sum() == 0:
            break
    sim.run(chunk)


def rotational(sim):
    st = sim.state
    return sum(0.5 * float(np.dot(st["inertia"][i], st["omega_body"][i] ** 2)) for i in range(sim.n))


def tilted_pair(tilt_deg, depth, x_offset=0.002):
    """Tablet B turned by tilt about x, above A and shifted in x, at the height where the
    exact kernel gives ``depth``: an off-centre contact, so both start spinning."""
    h = math.radians(tilt_deg) / 2
    qb = [math.cos(h), math.sin(h), 0.0, 0.0]
    lo, hi = 0.0, 0.02
    for _ in range(80):
        z = 0.5 * (lo + hi)
        d = _probe.tablet_tablet(TABLET.kernel_params(), [0, 0, 0], [1, 0, 0, 0], [x_offset, 0, z], qb)["depth"][0]
        lo, hi = (z, hi) if d > depth else (lo, z)
    return [{"position": [0.0, 0.0, 0.0]},
            {"position": [x_offset, 0.0, z], "orientation": {"axis": [1, 0, 0], "angle_deg": tilt_deg}}]


D5 = 0.05 * L2                                   # 5 % of the tablet's size
PUSH_APART = {
    # the acceptance case: cap on cap, the normal through both centres
    "two tablets": (TABLET_420MG, [{"position": [0, 0, 0]}, {"position": [0, 0, L2 - D5]}], {}, {}),
    # off-centre: most of what is released goes into spin (no friction: the normal law alone)
    "two tablets, tilted 30 deg": (TABLET_420MG, tilted_pair(30.0, D5), {"friction": 0.0}, {}),
    "two spheres": (sphere(0.008), [{"position": [0, 0, 0]}, {"position": [0, 0, 0.0076]}], {}, {}),
    "tablet on the floor": (TABLET_420MG, [{"position": [0, 0, L2 / 2 - D5]}], {}, {"floor": FLOOR}),
    "tablet on the drum wall": (TABLET_420MG, [{"position": [0, 0, -(R - L2 / 2 + D5)]}], {}, {"drum": DRUM}),
    # Hertz releases its spring energy less the damping's share; a finer dt than auto
    # (the push-apart lasts ~10 auto steps, 2 % off; first order in dt)
    "two Hertz spheres": (sphere(0.008), [{"position": [0, 0, 0]}, {"position": [0, 0, 0.0076]}],
                          {"normal_model": "hertz", "youngs_modulus": 5e6}, {"run": {"duration": 1.0, "dt": 1e-5}}),
    "Hertz sphere on the drum wall": (sphere(0.008), [{"position": [0, 0, -(R - 0.004 + 0.0004)]}],
                                      {"normal_model": "hertz", "youngs_modulus": 5e6},
                                      {"drum": DRUM, "run": {"duration": 1.0, "dt": 1e-5}}),
}


@pytest.mark.parametrize("case", PUSH_APART)
def test_a_start_overlap_releases_what_the_normal_law_says(case):
    """Gravity off, nothing moving: the bodies push apart with no guard stop, and the
    kinetic energy they gain (translation + spin, after they separate) is what the
    normal law releases from the start overlap, within 2 %."""
    particles, bodies, material, tables = PUSH_APART[case]
    tables = {"run": {"duration": 1.0}} | tables
    sim = Simulation(load_scene(scene_toml(gravity=[0, 0, 0], particles=particles, material=material or None,
                                           bodies=bodies, **tables)))
    ov = sim.start_overlaps
    assert len(ov) == 1
    assert ov.depth[0] == pytest.approx(0.05 * sim.size, rel=1e-6)
    law = sim.normal_law
    if law["model"] == "hertz":
        r = 0.004
        r_star = r / 2 if len(bodies) == 2 else 1 / (1 / r - 1 / R)
        spring = (8 / 15) * law["e_star"] * math.sqrt(r_star) * ov.depth[0] ** 2.5
        released = spring * derived.hertz_release_fraction(law["beta"])
        assert sim.start_overlap_energy == pytest.approx(spring, rel=1e-12)    # the guard's bound
    else:
        e2 = sim.scene.material.restitution ** 2
        released = 0.5 * e2 * law["k1"] * ov.depth[0] ** 2
        assert sim.start_overlap_energy == pytest.approx(released, rel=1e-12)
    assert ov.energy(law, free_release=True) == pytest.approx(released, rel=1e-12)
    run_until_apart(sim)
    gained = sim.energy()[0]
    assert gained == pytest.approx(released, rel=0.02)
    if "tilted" in case:
        assert rotational(sim) > 0.3 * gained


def test_hertz_release_fraction():
    """1 without damping; less the more the damping; the e = 0.707 value against an
    independent fine integration in time of the dimensionless law."""
    assert derived.hertz_release_fraction(0.0) == pytest.approx(1.0, abs=1e-9)
    betas = [derived.hertz_damping_ratio(e) for e in (0.3, 0.5, 0.707, 0.9)]
    phis = [derived.hertz_release_fraction(b) for b in betas]
    assert all(a < b for a, b in zip(phis, phis[1:]))
    c = math.sqrt(5.0) * abs(betas[2])
    u, v, h = 1.0, 0.0, 1e-5                   # u'' = -max(0, u^1.5 + c u^0.25 u'), semi-implicit Euler
    while u > 0.0:
        v -= h * max(0.0, u ** 1.5 + c * u ** 0.25 * v)
        u += h * v
    assert phis[2] == pytest.approx(0.5 * v * v / 0.4, rel=1e-3)


# ------------------------------------------------------------------ the guard's messages
def touching_pair(depth, dt):
    return scene_toml(gravity=[0, 0, 0], run={"duration": 1.0, "dt": dt, "output_interval": 0.01},
                      particles=TABLET_420MG, bodies=[{"position": [0, 0, 0]}, {"position": [0, 0, L2 - depth]}])


def test_no_false_alarm_for_a_start_overlap():
    """Two tablets 0.1 mm in overlap, gravity off: once 'energy grew from 0 J ... lower
    run.dt' at the first chunk, at any dt; now they part in peace."""
    sim = Simulation(load_scene(touching_pair(1e-4, 1e-9)))
    sim.run(1000)
    sim = Simulation(load_scene(touching_pair(1e-4, 1e-6)))
    run_until_apart(sim)
    assert sim.energy()[0] == pytest.approx(sim.start_overlap_energy, rel=0.01)


def test_a_too_large_dt_still_gets_the_dt_advice():
    """The same start overlap at 3e-4 s, beyond leapfrog's limit 2 sqrt(m_eff/k2): one
    step flings the tablets apart with far more than the spring held."""
    sim = Simulation(load_scene(touching_pair(D5, 3e-4)))
    with pytest.raises(NumericalFailure) as err:
        sim.run(10)
    msg = str(err.value)
    assert "energy grew" in msg and "lower run.dt" in msg and "start pose's 1 overlap can release" in msg


def test_the_guard_at_step_0_names_the_start_pose():
    """A pose deeper than the limit set after construction (a saved frame, say): the
    guard trips before the first move, and says it is the pose, not dt."""
    sim = Simulation(load_scene(touching_pair(1e-4, 1e-6)))
    sim.state["position"][1, 2] = L2 - 0.0007
    sim.recount_start_pose()
    assert sim.start_overlaps.max_depth == pytest.approx(0.0007, rel=1e-9)
    with pytest.raises(NumericalFailure) as err:
        sim.run(10)
    msg = str(err.value)
    assert "start pose overlaps" in msg and "body[0] and body[1] overlap by 0.7 mm" in msg
    assert "limit 0.51 mm" in msg and "lower run.dt" not in msg
    assert sim.step == 0


def test_a_pose_near_the_limit_pushed_past_it_names_both_causes():
    """Two tablets 0.5 mm in overlap (limit 0.51 mm, so it loads) and closing at 2 m/s:
    the first steps push the overlap to sqrt(0.5^2 mm^2 + m* v^2 / k1) = 0.53 mm.  The
    message names the start pose, and dt as the other possible cause."""
    bodies = [{"position": [0, 0, 0], "velocity": [0, 0, 1.0]},
              {"position": [0, 0, L2 - 0.0005], "velocity": [0, 0, -1.0]}]
    sim = Simulation(load_scene(scene_toml(gravity=[0, 0, 0], particles=TABLET_420MG, bodies=bodies)))
    with pytest.raises(NumericalFailure) as err:
        sim.run(100)
    msg = str(err.value)
    assert 0 < sim.step < 100
    assert "after a start whose overlaps come close to it (body[0] and body[1] overlap by 0.5 mm)" in msg
    assert "Start from a pose with shallower overlaps" in msg and "lower run.dt" in msg


# ------------------------------------------------------------------ a settled bed
def bed(n, overlap=1e-6):
    """n 420 mg tablets lying flat in radial columns, cap on cap, the outer ones on the drum
    wall, each contact ``overlap`` deep; and the number of columns."""
    r1 = TABLET.bounding_radius
    ys = np.arange(-DRUM["width"] / 2 + 1.01 * r1, DRUM["width"] / 2 - 1.01 * r1, 2.002 * r1)
    ths = np.arange(-1.2, 1.2, 2.002 * r1 / (R - 9 * L2))
    out = []
    for k in range(10):
        r = R - L2 / 2 + overlap - k * (L2 - overlap)
        for th in ths:
            for y in ys:
                out.append({"position": [r * math.sin(th), float(y), -r * math.cos(th)],
                            "orientation": {"axis": [0, 1, 0], "angle_deg": math.degrees(math.atan2(
                                math.sin(th), -math.cos(th)))}})
    return out[:n], len(ths) * len(ys)


def test_a_1500_tablet_bed_touching_everywhere_loads_fast():
    """Every contact of the bed is found (one per column on the wall, one per tablet above
    it), at the depth it was built with; loading and building stay well under a second
    (linear in N; 0.2 s measured)."""
    import time
    bodies, columns = bed(1500)
    text = scene_toml(particles=TABLET_420MG, drum=DRUM, bodies=bodies)
    t = time.perf_counter()
    sim = Simulation(load_scene(text))
    took = time.perf_counter() - t
    ov = sim.start_overlaps
    on_wall = int(np.sum(ov.other < 0))
    assert on_wall == columns and len(ov) - on_wall == 1500 - columns
    assert np.allclose(ov.depth, 1e-6, rtol=1e-3)
    assert took < 5.0


def test_the_check_reports_the_start_pose():
    from pancoat.core.stability import check_scene
    chk = check_scene(load_scene(touching_pair(1e-4, "auto")))
    note = [n for n in chk.notes if n.startswith("start pose")]
    assert note == ["start pose: 1 contact, the deepest 0.1 mm (body[0] and body[1] overlap by 0.1 mm; limit "
                    "0.51 mm); their springs can release 7.29e-05 J, which the guard counts"]
    assert not [n for n in check_scene(load_scene(touching_pair(-1e-4, "auto"))).notes if n.startswith("start")]
