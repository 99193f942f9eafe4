"""Drum analysis on known cases: a tilted bed at rest, a rigid-body rotation, the regimes,
too few particles, steady-state detection, and one tiny real run through the CLI (fill
reached, ``pancoat analyze --json``)."""
import json
import math

import numpy as np
import pytest

from factories import pancoat, scene_toml, sphere
from pancoat.core import analysis as A

R, W, D = 0.145, 0.105, 0.0075


def tilted_bed(angle_deg, level=-0.04, seed=0):
    """A jittered close packing of spheres inside the drum below the line through
    (0, level) at angle_deg, rising towards -x (as a drum turning at +y leaves it)."""
    rng = np.random.default_rng(seed)
    a = D
    xs = np.arange(-R, R, a)
    ys = np.arange(-W / 2 + D / 2, W / 2 - D / 2, a)
    zs = np.arange(-R, R, a * math.sqrt(3) / 2)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    p = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    p[:, 0] += (np.round((p[:, 2] + R) / (a * math.sqrt(3) / 2)) % 2) * a / 2
    p += rng.normal(0.0, 0.03 * D, p.shape)
    m = -math.tan(math.radians(angle_deg))
    keep = (np.hypot(p[:, 0], p[:, 2]) < R - D / 2) & (p[:, 2] < m * p[:, 0] + level)
    return p[keep]


@pytest.mark.parametrize("angle", [0.0, 20.0, 35.0])
def test_bed_at_rest_gives_the_angle_of_its_tilted_surface(angle):
    p = tilted_bed(angle)
    fs = A.surface_frame(p, np.zeros_like(p), R, D, width=W)
    assert fs.ok, fs.reason
    assert fs.angle_deg == pytest.approx(angle, abs=1.0)
    # downhill is +x for a surface rising towards -x; the chord ends lie on the wall
    if angle > 0:
        assert fs.line_dir[0] > 0 and fs.line_dir[1] < 0
    for end in fs.chord:
        assert np.hypot(*end) == pytest.approx(R, rel=1e-9)
    assert np.all(fs.v_profile[np.isfinite(fs.v_profile)] == 0.0)


def test_saltating_particles_do_not_tilt_the_surface():
    p = tilted_bed(30.0)
    rng = np.random.default_rng(1)
    # 40 particles in flight above the bed, scattered over its upper half
    fly = np.stack([rng.uniform(-0.1, 0.05, 40), rng.uniform(-0.04, 0.04, 40), rng.uniform(0.0, 0.06, 40)], 1)
    q = np.concatenate([p, fly])
    clean = A.surface_frame(p, np.zeros_like(p), R, D, width=W)
    noisy = A.surface_frame(q, np.zeros_like(q), R, D, width=W)
    assert noisy.ok and abs(noisy.angle_deg - clean.angle_deg) < 1.0


def test_rigid_rotation_gives_a_flat_profile_of_omega_times_the_offset():
    """v = omega e_y x r: along a straight line the along-line velocity is
    -omega (r x u) = omega (n_up . r), the same at every chord distance."""
    omega = 0.6283
    p = tilted_bed(30.0)
    v = np.stack([omega * p[:, 2], np.zeros(len(p)), -omega * p[:, 0]], axis=1)
    fs = A.surface_frame(p, v, R, D, width=W)
    assert fs.ok
    u = fs.line_dir
    n_up = np.array([-u[1], u[0]]) * np.sign(u[0])
    expected = omega * float(np.mean(p[fs.top][:, [0, 2]] @ n_up))
    prof = fs.v_profile[np.isfinite(fs.v_profile)]
    assert len(prof) == len(fs.x_bins)              # every bin has top-layer particles
    assert expected < 0                             # the bed below the axis moves uphill
    assert np.all(np.abs(prof - expected) < 0.05 * abs(expected))
    assert fs.mean_speed == pytest.approx(expected, rel=1e-9)


def test_froude_and_regimes():
    w6 = 6 * 2 * math.pi / 60
    assert A.froude(0.145, w6) == pytest.approx(w6**2 * 0.145 / 9.81)
    assert A.flow_regime(A.froude(0.145, w6)) == "rolling"           # 29 cm, 6 rpm
    assert A.flow_regime(A.froude(0.29, 2 * w6)) == "cascading"      # 58 cm, 12 rpm
    assert A.flow_regime(0.3) == "cataracting"
    assert A.flow_regime(A.froude(0.5, 2 * math.pi)) == "centrifuging"   # 1 m drum, 60 rpm
    assert set(A.REGIMES) == {"rolling", "cascading", "cataracting", "centrifuging"}


def test_centrifuging_bed_has_no_surface():
    """Particles lining the whole wall (a centrifuged bed) are recognised, not fitted."""
    rng = np.random.default_rng(2)
    th = rng.uniform(0, 2 * math.pi, 3000)
    r = R - D / 2 - rng.uniform(0, 2 * D, 3000)
    p = np.stack([r * np.cos(th), rng.uniform(-0.04, 0.04, 3000), r * np.sin(th)], axis=1)
    fs = A.surface_frame(p, np.zeros_like(p), R, D, width=W)
    assert not fs.ok and "centrifuging" in fs.reason and math.isnan(fs.angle_deg)


def test_too_few_particles_is_not_ok_with_a_reason():
    p = tilted_bed(30.0)[:20]
    fs = A.surface_frame(p, np.zeros_like(p), R, D)
    assert not fs.ok and "20 particles" in fs.reason and math.isnan(fs.angle_deg)
    assert np.all(np.isnan(fs.v_profile))


def test_steady_state_detection_on_synthetic_series():
    rng = np.random.default_rng(3)
    t = np.arange(0, 10, 0.05)
    angle = 30 + 8 * np.exp(-t / 1.0) + rng.normal(0, 0.5, t.size)
    speed = 0.1 * (1 - np.exp(-t / 1.0)) + rng.normal(0, 0.003, t.size)
    st = A.steady_state(t, angle, speed)
    assert st.steady and 1.0 < st.start < 4.0
    # still climbing at the end: not steady, and says why
    st = A.steady_state(t, 30 + 0.8 * t + rng.normal(0, 0.3, t.size), speed)
    assert not st.steady and "drifts" in st.reason


TINY = scene_toml(
    # dt ~1/18 of the contact time: coarse but stable, and keeps the test short
    run={"duration": 0.1, "dt": 1e-5, "output_interval": 0.05},
    particles=sphere(0.008),
    drum={"diameter": 0.12, "width": 0.04, "speed_rpm": 10, "fill_fraction": 0.3})


def test_analyze_json_on_a_tiny_settled_run(tmp_path):
    """A small sphere drum filled to 0.3: the settled bed's surface gives about 0.3, the
    HDF5 file holds it, and ``pancoat analyze --json`` prints strict JSON with the contract's
    fields."""
    scene, out = tmp_path / "tiny.toml", tmp_path / "tiny.h5"
    scene.write_text(TINY)
    r = pancoat("run", str(scene), "-o", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    r = pancoat("analyze", str(out), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert d["fill_fraction_asked"] == 0.3
    assert d["fill_fraction_reached"] == pytest.approx(0.3, abs=0.03)
    assert d["rotation_start"] > 0.25 and d["regime"] == "rolling"
    assert len(d["time"]) == len(d["angle_deg"]) == round((d["rotation_start"] + 0.1) / 0.05) + 1
    # the settled bed is level; the bed at rest has a defined surface in every settled frame
    i0 = d["time"].index(d["rotation_start"])
    assert d["angle_deg"][i0] < 5.0
    assert abs(sum(d["contact_fractions"].values()) - 1.0) < 1e-9
    for k in ("steady", "steady_time", "steady_criterion", "x_bins", "profile_mean", "profile_std",
              "angle_mean", "angle_std", "froude", "warnings"):
        assert k in d
    # a file without a drum is refused with exit 2 and one line
    r = pancoat("analyze", str(tmp_path / "missing.h5"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1
