"""Extreme cases, each with a specific expected outcome: finite and bounded, the right
answer, or a clear refusal.  Decisions recorded here:

- Two bodies closer than 90 % of the particle size (coincident is the extreme) are
  refused at scene load: they would overlap by more than the guard's 10 % in any
  orientation, so the run could only fail.  Shallower overlaps are the guard's (exit 3).
- 60 rpm in a 29 cm drum is Fr = 0.58: 76 % of the critical speed 78.55 rpm.  The check
  reports it as cataracting with that share; Fr >= 1 (90 rpm here) is centrifuging.
"""
import json
import math
import subprocess
import sys

import h5py
import numpy as np
import pytest

from factories import FLOOR, TABLET_420MG, TABLET_8MM, pancoat, scene_path, scene_toml, sphere
from pancoat.core.scene import SceneError, load_scene
from pancoat.core.shapes import TabletGeometry
from pancoat.core.simulation import Simulation
from pancoat.core.stability import check_scene

PY = sys.executable
E = 0.707
#: the dissertation's 29 cm pan, 10.5 cm wide
DRUM_29 = {"diameter": 0.29, "width": 0.105}

# (L1, L2, L3) in mm: the shape families the geometry supports
SHAPES = {"flat": (3.0, 3.0, 8.0), "lens": (0.0, 4.0, 10.0), "thin": (0.5, 0.8, 10.0),
          "near_spherical": (0.5, 9.9, 10.0)}


def lowest_point_depth(g: TabletGeometry, tilt: float) -> float:
    """Support function of the tablet turned by ``tilt`` about x, in the direction -z:
    how far its lowest point lies below the centre (rims, caps and band, exactly)."""
    d = np.array([0.0, math.sin(tilt), -math.cos(tilt)])      # world -z in the body frame
    ph = np.linspace(0.0, 2.0 * math.pi, 3601)
    h = -math.inf
    for z in (g.edge_thickness / 2, -g.edge_thickness / 2):
        h = max(h, float(np.max(g.rim_radius * (np.cos(ph) * d[0] + np.sin(ph) * d[1]) + z * d[2])))
    if g.is_flat:
        h = max(h, abs(d[2]) * g.edge_thickness / 2) if abs(abs(d[2]) - 1) < 1e-12 else h
    else:
        for s in (1.0, -1.0):
            if s * d[2] >= math.cos(g.beta):
                h = max(h, -s * g.cap_offset * d[2] + g.cap_radius)
    if abs(d[2]) <= math.sin(g.alpha):
        h = max(h, g.band_radius)
    return h


def drop(dims_mm, tilt_deg, v0=1.0, material=None):
    """A tablet released 20 um above the floor moving down at v0, tilted about x.
    Returns (sim, vz at the end of the first contact, max depth, KE before and after)."""
    L1, L2, L3 = (x * 1e-3 for x in dims_mm)
    g = TabletGeometry(L1, L2, L3)
    z0 = float(lowest_point_depth(g, math.radians(tilt_deg))) + 2e-5
    sim = Simulation(load_scene(scene_toml(
        run={"duration": 0.01, "output_interval": 0.01},
        material={"density": 1100.0, "friction": 0.4} | (material or {}),
        particles={"shape": "tablet", "diameter": L3, "center_thickness": L2, "edge_thickness": L1},
        floor=FLOOR, bodies=[{"position": [0.0, 0.0, z0], "velocity": [0.0, 0.0, -v0],
                              "orientation": {"axis": [1.0, 0.0, 0.0], "angle_deg": tilt_deg}}])))
    ke0 = sim.energy()[0]
    touched, depth, vz = False, 0.0, None
    for _ in range(int(0.003 / sim.dt)):
        sim.run(1)
        depth = max(depth, sim.engine.max_depth())
        now = int(np.sum(sim.counts())) > 0
        touched |= now
        if touched and not now and vz is None:
            vz = float(sim.state["velocity"][0, 2])
            ke1 = sim.energy()[0]
            break
    assert vz is not None, "the first contact never ended"
    return sim, g, vz, depth, ke0, ke1


def rim_tilts(g):
    """Tilts (deg) that put a cap, exactly the cap/rim edge, mid-rim, exactly the rim/band
    edge and the band lowest."""
    beta, top = math.degrees(g.beta), 90.0 - math.degrees(g.alpha)
    return {"flat": 0.0, "cap-rim edge": beta, "mid rim": 0.5 * (beta + top), "rim-band edge": top,
            "on band": 90.0, "30 deg": 30.0}


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_tablet_shapes_dropped_in_every_orientation(shape):
    """Finite; no overlap beyond the loading spring's own peak v0 sqrt(m/k1) (any lever arm
    only lowers the effective mass); no energy gained; and where the normal passes through
    the centre (flat on a face or the band, and every pose of a near-sphere) the
    rebound is e = 0.707."""
    dims = SHAPES[shape]
    g = TabletGeometry(*(x * 1e-3 for x in dims))
    m = g.mass(1100.0)
    for name, tilt in rim_tilts(g).items():
        sim, g, vz, depth, ke0, ke1 = drop(dims, tilt)
        assert np.all(np.isfinite(sim.state["position"])) and np.all(np.isfinite(sim.state["omega_world"]))
        assert depth <= 1.02 * 1.0 * math.sqrt(m / 2.918e4), (name, depth)
        assert ke1 <= ke0 * (1 + 1e-6), name
        # a rim blow turns translation into spin; it still keeps a sizeable share
        assert math.sqrt(ke1 / ke0) > 0.4, (name, ke1 / ke0)
        central = name in ("flat", "on band") or shape == "near_spherical"
        if central:
            assert vz == pytest.approx(E, rel=0.02), name


def test_stiffness_1e8_with_dt_auto_is_finite_and_right():
    """k1 = 1e8 N/m (3400x the default): dt = auto follows the contact time down, the
    check passes, and the flat drop still rebounds at e = 0.707 with a tiny overlap."""
    sim, g, vz, depth, ke0, ke1 = drop(SHAPES["flat"], 0.0, material={"loading_stiffness": 1e8})
    chk = check_scene(sim.scene)
    assert chk.stable and chk.steps_per_contact == pytest.approx(50, rel=0.05)
    assert vz == pytest.approx(E, rel=0.01)
    assert depth <= 1.02 * math.sqrt(g.mass(1100.0) / 1e8)


def test_dt_ten_times_the_limit_refused_then_caught_with_force(tmp_path):
    scene = tmp_path / "drop.toml"
    scene.write_text(open(scene_path("drop_on_floor.toml")).read())
    limit = check_scene(load_scene(scene)).dt_limit
    dt = 10 * limit
    sets = ["--set", f"run.dt={dt!r}", "--set", "run.output_interval=0.005"]
    r = pancoat("check", str(scene), *sets)
    assert r.returncode == 2 and r.stderr.startswith(f"run.dt = {dt:.4g}") and "--force" in r.stderr
    out = tmp_path / "o.h5"
    r = pancoat("run", str(scene), "-o", str(out), "--quiet", *sets)
    assert r.returncode == 2 and not out.exists()
    r = pancoat("run", str(scene), "-o", str(out), "--quiet", "--force", *sets)
    assert r.returncode == 3, r.stderr
    with h5py.File(out) as f:
        assert not f.attrs["complete"] and "failure" in f.attrs
        assert f["frames/time"].shape[0] >= 2        # the frames before the failure are kept
        assert np.all(np.isfinite(f["frames/position"][()]))


@pytest.mark.parametrize("second", [[0.0, 0.0, 0.0], [0.0, 0.0, 0.001]])
def test_coincident_or_deeply_overlapping_tablets_are_refused_at_load(second):
    def two(second):
        return scene_toml(particles=TABLET_420MG, bodies=[{"position": [0.0, 0.0, 0.0]}, {"position": second}])

    with pytest.raises(SceneError) as err:
        load_scene(two(second))
    assert err.value.key == "body[1].position" and "body[0]" in str(err.value)
    # far enough apart: accepted
    load_scene(two([0.0, 0.0, 0.006]))


@pytest.mark.parametrize("particles", [TABLET_8MM, sphere(0.008)], ids=["tablet", "sphere"])
def test_particle_exactly_on_the_drum_axis(particles):
    """A particle at r = 0 (where the drum kernel's radial direction is undefined) falls,
    bounces out and stays at the wall near the bottom.  A lone tablet rocks and rolls there:
    at 1.5 s it sits 4-25 degrees up the rising side or just past the bottom, depending on
    dt (measured at 1e-6 to 3.7e-6 s), so the check is a 35 degree sector, not a spot."""
    sim = Simulation(load_scene(scene_toml(run={"duration": 1.5, "output_interval": 0.5}, particles=particles,
                                           drum=DRUM_29 | {"speed_rpm": 6},
                                           bodies=[{"position": [0.0, 0.0, 0.0]}])))
    sim.run(int(round(1.5 / sim.dt)))
    x, y, z = sim.state["position"][0]
    assert np.all(np.isfinite(sim.state["position"]))
    assert math.hypot(x, z) == pytest.approx(0.145 - 0.004, abs=2.5e-3)    # touching the wall
    assert z < -math.hypot(x, z) * math.cos(math.radians(35.0)) and abs(y) < 1e-9


def test_60_rpm_in_a_29_cm_drum_froude_report_and_bounded_run():
    def text(rpm):
        return scene_toml(run={"duration": 0.3}, particles=sphere(0.008) | {"count": 40},
                          drum={"diameter": 0.29, "width": 0.05, "speed_rpm": rpm})

    chk = check_scene(load_scene(text(60)))
    assert chk.froude == pytest.approx((2 * math.pi) ** 2 * 0.145 / 9.81, rel=1e-12)
    assert chk.regime.startswith("cataracting") and "76%" in chk.regime
    assert check_scene(load_scene(text(90))).regime.startswith("centrifuging")
    sim = Simulation(load_scene(text(60)))
    sim.run(int(round(0.3 / sim.dt)))
    pos = sim.state["position"]
    assert np.all(np.isfinite(pos))
    assert np.all(np.hypot(pos[:, 0], pos[:, 2]) < 0.145)             # all inside the drum
    assert np.max(np.linalg.norm(sim.state["velocity"], axis=1)) < 3 * 2 * math.pi * 0.145


def test_one_and_zero_particles_run_to_completion(make_scene, tmp_path):
    scene = make_scene("few.toml", run={"duration": 0.01, "output_interval": 0.005},
                       particles=TABLET_8MM | {"count": 1}, drum=DRUM_29 | {"settle_time": 0.0})
    for count in (1, 0):
        out = tmp_path / f"n{count}.h5"
        r = pancoat("run", str(scene), "-o", str(out), "--quiet", "--set", f"particles.count={count}")
        assert r.returncode == 0, r.stderr
        with h5py.File(out) as f:
            assert f.attrs["complete"] and f["frames/time"].shape == (3,)
            assert f["frames/position"].shape == (3, count, 3)
            assert np.all(np.isfinite(f["frames/position"][()]))
        r = pancoat("check", str(scene), "--json", "--set", f"particles.count={count}")
        assert r.returncode == 0 and json.loads(r.stdout)["particles"] == count


def test_20000_tablets_construct_and_step_within_2_gb():
    """Measured in a fresh process, so the peak RSS is this case's alone."""
    code = """
import resource
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation
sim = Simulation(load_scene(%r))
sim.run(20)
import numpy as np
assert sim.n == 20000 and np.all(np.isfinite(sim.state["position"]))
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
""" % scene_toml(particles=TABLET_8MM | {"count": 20000}, drum={"diameter": 0.58, "width": 0.3, "speed_rpm": 6})
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rss_bytes = int(r.stdout.split()[-1]) * 1024
    assert rss_bytes < 2 * 1024 ** 3
