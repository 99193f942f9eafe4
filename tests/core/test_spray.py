"""[[spray]] and [coating]: the loader's checks by key, the guns' rays, the coating state
a run carries (exact mass balance, /coating in the HDF5 file, a resume that continues it
bit for bit), and a dry scene that runs and allocates none of it."""
import math

import h5py
import numpy as np
import pytest

from pancoat.core import spray as spray_mod
from pancoat.core.checkpoint import prepare_resume
from pancoat.core.runner import DONE, INTERRUPTED, resume_to_file, run_to_file
from pancoat.core.scene import SceneError, load_scene
from pancoat.core.simulation import Simulation

from factories import TABLET_8MM, scene_toml, table

GUN = {"rate": 3.3e-4, "solids_fraction": 0.15}


def drum_scene(count=60, duration=0.3, sprays=({"gun_to_bed": 0.03, "start": "settled"} | GUN,), **run):
    text = scene_toml(run={"duration": duration, "output_interval": 0.02, "checkpoint_interval": 0} | run,
                      material={"density": 1200.0, "loading_stiffness": 2.918e3},
                      particles=TABLET_8MM | {"count": count},
                      drum={"diameter": 0.08, "width": 0.03, "speed_rpm": 30.0, "settle_time": 0.1})
    for sp in sprays:
        text += table("spray", sp, array=True)
    return text


def sphere_on_axis(radius=0.005, distance=0.05, half_angle=20.0, rays=20000, casts=3):
    """One fixed sphere on the axis of a uniform cone, nothing else to hit."""
    text = scene_toml(run={"duration": casts * 1e-3, "dt": 1e-5, "output_interval": casts * 1e-3},
                      particles={"shape": "sphere", "diameter": 2 * radius},
                      bodies=[{"position": [0.0, 0.0, 0.0], "fixed": True}])
    text += table("spray", {"position": [0.0, 0.0, distance], "direction": [0.0, 0.0, -1.0], "pattern": "cone",
                            "half_angle_deg": half_angle, "start": 0.0} | GUN, array=True)
    text += table("coating", {"rays": rays, "interval": 1e-3})
    return text


# ------------------------------------------------------------------- the loader
@pytest.mark.parametrize("keys, key, fragment", [
    ({"position": [0, 0, 0.05], "direction": [0, 0, -1]}, "spray[0].position", "outside the drum"),
    ({"position": [0, 0.02, 0.0], "direction": [0, 0, -1]}, "spray[0].position", "outside the drum"),
    ({"gun_to_bed": 0.03, "rate": -1e-4}, "spray[0].rate", "> 0"),
    ({"gun_to_bed": 0.03, "solids_fraction": 0.0}, "spray[0].solids_fraction", "(0, 1]"),
    ({"gun_to_bed": 0.03, "solids_fraction": 1.5}, "spray[0].solids_fraction", "(0, 1]"),
    ({"gun_to_bed": 0.03, "half_angles_deg": [90, 8]}, "spray[0].half_angles_deg", "(0, 90)"),
    ({"gun_to_bed": 0.03, "pattern": "cone", "half_angle_deg": 95}, "spray[0].half_angle_deg", "(0, 90)"),
    ({"gun_to_bed": 0.03, "pattern": "cone", "half_angles_deg": [20, 8]}, "spray[0].half_angles_deg", "half_angle_deg"),
    ({"gun_to_bed": 0.03, "direction": [0, 0, -1]}, "spray[0].direction", "gun_to_bed"),
    ({"direction": [0, 0, -1]}, "spray[0].position", "required"),
    ({"gun_to_bed": 0.09}, "spray[0].gun_to_bed", "outside the drum"),
    ({"gun_to_bed": 0.03, "distribution": "gaussian"}, "spray[0].sigma_deg", "required"),
    ({"gun_to_bed": 0.03, "sigma_deg": 5}, "spray[0].sigma_deg", "gaussian"),
    ({"gun_to_bed": 0.03, "distribution": "csv"}, "spray[0].profile", "required"),
    ({"gun_to_bed": 0.03, "start": 2.0, "stop": 1.0}, "spray[0].stop", "after start"),
    ({"gun_to_bed": 0.03, "start": "later"}, "spray[0].start", "steady"),
    ({"gun_to_bed": 0.03, "nozzle": 1}, "spray[0].nozzle", "unknown key"),
])
def test_bad_spray_keys_are_refused_by_key(keys, key, fragment):
    sp = GUN | keys
    with pytest.raises(SceneError) as e:
        load_scene(drum_scene(sprays=(sp,)))
    assert e.value.key == key, str(e.value)
    assert fragment in str(e.value)


def test_a_measured_profile_is_read_relative_to_the_scene_and_checked(tmp_path):
    (tmp_path / "fan.csv").write_text("angle_deg,weight\n0,1.0\n10,0.8\n25,0.1\n")
    scene = tmp_path / "s.toml"
    scene.write_text(drum_scene(sprays=(GUN | {"gun_to_bed": 0.03, "distribution": "csv", "profile": "fan.csv",
                                               "half_angles_deg": [25, 8]},)))
    sp = load_scene(scene).sprays[0]
    assert sp.profile_table == ((0.0, 1.0), (10.0, 0.8), (25.0, 0.1))
    (tmp_path / "fan.csv").write_text("angle_deg,weight\n0,1.0\n10,0.8\n")      # stops short of 25 deg
    with pytest.raises(SceneError) as e:
        load_scene(scene)
    assert e.value.key == "spray[0].profile" and "span 0 to the half-angle 25" in str(e.value)


def test_coating_without_a_spray_and_a_gun_to_bed_without_a_bed_are_refused():
    with pytest.raises(SceneError) as e:
        load_scene(drum_scene(sprays=()) + "[coating]\nrays = 100\n")
    assert e.value.key == "coating"
    with pytest.raises(SceneError) as e:
        load_scene(drum_scene(count=20))
    assert e.value.key == "spray[0].gun_to_bed" and "at least 50 particles" in str(e.value)


def test_a_scene_with_sprays_writes_and_reads_back_equal():
    sc = load_scene(drum_scene(sprays=(GUN | {"gun_to_bed": 0.03},
                                       GUN | {"position": [0.0, 0.005, 0.01], "direction": [0.2, 0, -1],
                                              "pattern": "cone", "distribution": "gaussian", "sigma_deg": [6, 9]})))
    assert load_scene(sc.to_toml()) == sc
    assert sc.coating is not None and sc.coating.rays == "auto"
    assert abs(np.linalg.norm(sc.sprays[1].direction) - 1) < 1e-15


# ---------------------------------------------------------------------- the rays
def test_a_sphere_on_a_cone_axis_collects_its_solid_angle_share():
    r, L, phi = 0.005, 0.05, 20.0
    sim = Simulation(load_scene(sphere_on_axis(r, L, phi)))
    sim.run(int(round(sim.total_duration / sim.dt)))
    c = sim.coater
    emitted, hit = c.nozzle_counts[0, 0], c.nozzle_counts[0, 1]
    want = (1 - math.cos(math.asin(r / L))) / (1 - math.cos(math.radians(phi)))
    assert c.casts == 3 and emitted == 3 * 20000
    assert abs(hit / emitted / want - 1) < 0.01, (hit / emitted, want)
    # everything else misses (no walls): the balance is exact in rays
    assert c.nozzle_counts[0, 5] == emitted - hit and c.hits.sum() == hit


def test_rays_are_stratified_seeded_and_inside_the_pattern():
    sc = load_scene(drum_scene(sprays=(GUN | {"position": [0, 0, 0.01], "direction": [0, 0, -1],
                                              "half_angles_deg": [30, 10]},)))
    nz = spray_mod.place(sc.sprays[0], 0, sc)
    a, b = np.empty((4000, 3)), np.empty((4000, 3))
    spray_mod.gun_rays(nz, 4000, 7, 12, a)
    spray_mod.gun_rays(nz, 4000, 7, 12, b)
    assert np.array_equal(a, b)
    spray_mod.gun_rays(nz, 4000, 7, 13, b)
    assert not np.array_equal(a, b)
    fwd = a @ nz.direction
    x, y = (a @ nz.along) / fwd, (a @ nz.across) / fwd
    e = (x / nz.tan_half[0]) ** 2 + (y / nz.tan_half[1]) ** 2
    assert e.max() <= 1 + 1e-12 and e.max() > 0.95
    # uniform in solid angle: the share inside half the along-angle matches the solid angle
    # of that part of the ellipse, cos^3-weighted (a check of the acceptance step)
    tan_a = math.tan(math.radians(30))
    assert abs(np.mean(np.abs(x) < 0.5 * tan_a) - _solid_share(30, 10, 0.5)) < 0.03


def _solid_share(a_deg, c_deg, frac):
    """Share of the elliptical cone's solid angle with |X| < frac tan(a), by quadrature."""
    ta, tc = math.tan(math.radians(a_deg)), math.tan(math.radians(c_deg))
    g = np.linspace(-1, 1, 801)
    X, Y = np.meshgrid(g * ta, g * tc)
    w = ((X / ta) ** 2 + (Y / tc) ** 2 <= 1) * (1 + X * X + Y * Y) ** -1.5
    return float(w[np.abs(X) < frac * ta].sum() / w.sum())


# ------------------------------------------------------------------ a drum run
@pytest.fixture(scope="module")
def sprayed(tmp_path_factory):
    out = tmp_path_factory.mktemp("spray") / "run.h5"
    sim = Simulation(load_scene(drum_scene()))
    assert run_to_file(sim, out, "test").status == DONE
    return sim, out


def test_the_mass_balance_is_exact_in_rays_and_in_the_file(sprayed):
    sim, out = sprayed
    c = sim.coater
    n = c.nozzle_counts.sum(axis=0)
    assert c.casts > 50 and n[0] == c.casts * c.rays[0]
    assert n[0] == n[1] + n[2] + n[3] + n[4] + n[5] and n[1] == c.hits.sum() > 0
    assert n[2] + n[3] > 0                       # a fan in a narrow drum reaches the walls
    assert np.array_equal(c.region_hits.sum(axis=1), c.hits) and np.array_equal(c.map_hits.sum(axis=1), c.hits)
    with h5py.File(out) as f:
        g = f["coating"]
        F, N = f["frames/time"].shape[0], sim.n
        assert g["mass"].shape == (F, N) and g["region_mass"].shape == (F, N, 3)
        assert g["map"].shape == (N, c.layout.n_bins) and g["map"].attrs["area"].shape == (c.layout.n_bins,)
        assert np.array_equal(g["hits"][-1], c.hits)
        assert np.allclose(g["mass"][-1], c.hits * c.ray_mass, rtol=0, atol=0)
        total = g["mass"][-1].sum() + g["wall_loss"][-1] + g["missed"][-1]
        assert abs(total - g["emitted"][-1]) <= 1e-12 * g["emitted"][-1]
        assert np.all(np.diff(g["emitted"][()]) >= 0) and g["emitted"][0] == 0.0
        assert np.isclose(g["emitted"][-1], c.casts * c.rays[0] * c.ray_mass)
        # emitted mass follows the gun's solids rate over the casts
        assert np.isclose(g["emitted"][-1], 3.3e-4 * 0.15 * c.casts * c.interval, rtol=1e-3)
        for name in ("passes_rays", "passes_zone"):
            p = g[name][()]
            assert p.shape[1] == 4 and len(p) > 0 and np.all(p[:, 2] > p[:, 1])
            assert list(g.attrs["pass_columns"]) == ["particle", "t_in", "t_out", "hits"]
            # the passes' hits are each tablet's, never more than it holds
            per = np.bincount(p[:, 0].astype(int), weights=p[:, 3], minlength=N)
            assert np.all(per <= c.hits) and np.all(p[:, 3] >= 0)
        # a ray pass closes only after casts without hits: closed or open, every hit is in one
        rp = c.rays_passes
        open_hits = np.where(np.isnan(rp.t_in), 0, rp.hits_last - rp.hits_in)
        closed = np.bincount(rp.table()[:, 0].astype(int), weights=rp.table()[:, 3], minlength=N)
        assert np.array_equal(closed + open_hits, c.hits.astype(float))
        assert np.isfinite(g["mass"][()]).all()


def test_coating_starts_when_the_drum_starts_turning(sprayed):
    sim, out = sprayed
    with h5py.File(out) as f:
        t, m = f["frames/time"][()], f["coating/emitted"][()]
        start = f["coating"].attrs["start_time"][0]
    assert start == pytest.approx(sim.rotation_start)
    assert np.all(m[t < start - 1e-9] == 0) and m[-1] > 0


def test_a_stopped_sprayed_run_resumes_bit_identically(sprayed, tmp_path):
    _, ref = sprayed
    out = tmp_path / "run.h5"
    sim = Simulation(load_scene(drum_scene()))
    stop = sim.settle_steps + 7 * sim.coater.cast_every + 3          # mid-interval, spraying
    assert run_to_file(sim, out, "test", should_stop=lambda: sim.step >= stop).status == INTERRUPTED
    sim2, ck = prepare_resume(out, "test")
    assert sim2.coater.casts == sim.coater.casts > 0
    assert resume_to_file(sim2, ck, out, "test").status == DONE
    with h5py.File(ref) as a, h5py.File(out) as b:
        for name in ("hits", "region_mass", "emitted", "wall_loss", "missed", "map_hits", "passes_rays",
                     "passes_zone"):
            assert np.array_equal(a["coating"][name][()], b["coating"][name][()]), name
        assert np.array_equal(a["frames/position"][()], b["frames/position"][()])


def test_explain_shows_the_spray_stage_only_when_the_scene_has_one():
    wet = Simulation(load_scene(drum_scene())).explain()
    assert "between steps: spray" in wet and "rays per cast" in wet and "each ray carries" in wet
    dry_sim = Simulation(load_scene(drum_scene(sprays=())))
    dry = dry_sim.explain()
    assert "spray" not in dry.split("not run:")[0]
    assert "spray ray casting and coating state (no [[spray]])" in dry
    assert dry_sim.coater is None and "coating_mass" not in dry_sim.frame()


def test_auto_settings_follow_their_rules():
    sim = Simulation(load_scene(drum_scene()))
    c = sim.coater
    d = sim.scene.particles.geometry.equivalent_diameter
    v = spray_mod.AUTO_SURFACE_SPEED * abs(sim.scene.drum.omega) * sim.scene.drum.radius
    assert c.interval == pytest.approx(0.1 * d / v, rel=sim.dt / c.interval + 1e-9)
    want = 100 * sim.n * c.layout.n_bins / (spray_mod.AUTO_CATCH * c.casts_expected)
    assert min(c.rays) == max(spray_mod.AUTO_RAYS_MIN, math.ceil(want))
