"""`pancoat check` and the stability verdict `pancoat run` applies first (core/stability.py)."""
import json
import math

import numpy as np
import pytest

from factories import FLOOR, TABLET_420MG, pancoat, scene_path, scene_toml, sphere
from pancoat.core.scene import load_scene
from pancoat.core.shapes import SphereGeometry, TabletGeometry
from pancoat.core.stability import check_scene, lever_terms


def drop_toml(dt="auto", mu=0.4, shape="tablet"):
    """A 10.5 mm tablet (or sphere) 1 cm above the floor."""
    return scene_toml(run={"duration": 0.02, "output_interval": 0.01, "dt": dt},
                      material={"density": 1100.0, "friction": mu},
                      particles=TABLET_420MG if shape == "tablet" else sphere(0.0105),
                      floor=FLOOR, bodies=[{"position": [0.0, 0.0, 0.01]}])


def drop(dt="auto", mu=0.4, shape="tablet"):
    return load_scene(drop_toml(dt, mu, shape))


def test_sphere_limits_are_the_closed_forms():
    """Sphere on a floor: normal 2 sqrt(m/k2), tangential 2 sqrt(m/(3.5 K0)) (I = 2/5 m r^2)."""
    sc = drop(shape="sphere")
    chk = check_scene(sc)
    mat = sc.material
    m = sc.particles.geometry.mass(mat.density)
    lim = {l.interaction: l.dt_critical for l in chk.limits}
    assert lim["sphere-wall normal"] == pytest.approx(2 * math.sqrt(m / (mat.loading_stiffness / 0.707 ** 2)))
    k0 = mat.loading_stiffness * (1 - 0.33) / (1 - 0.33 / 2)
    assert lim["sphere-wall tangential"] == pytest.approx(2 * math.sqrt(m / 3.5 / k0), rel=1e-12)
    assert chk.stable and chk.margin == pytest.approx(min(lim.values()) / chk.dt)


def test_frictionless_scene_has_no_tangential_limit():
    names = [l.interaction for l in check_scene(drop(mu=0.0)).limits]
    assert names == ["tablet-wall normal"]


def test_tablet_lever_arm_matches_brute_force_over_the_surface():
    """The sampled max of (r x n)^T I^-1 (r x n) over the tablet's surface equals a dense
    brute force over rim normals (where the lever is largest for a thin tablet)."""
    g = TabletGeometry(0.0033, 0.0051, 0.0105)
    inertia = np.asarray(g.inertia(1100.0))
    w_n, w_t = lever_terms(g, inertia)
    p = np.array([g.rim_radius, 0.0, g.edge_thickness / 2])
    n_band = p / np.linalg.norm(p)
    n_cap = np.array([math.sin(g.beta), 0.0, math.cos(g.beta)])
    best = 0.0
    for s in np.linspace(0, 1, 2001):
        n = (1 - s) * n_band + s * n_cap
        n /= np.linalg.norm(n)
        c = np.cross(p, n)
        best = max(best, float(np.sum(c * c / inertia)))
    assert w_n == pytest.approx(best, rel=1e-3)
    assert w_t >= w_n > 0
    # a sphere: the normal passes through the centre; the tangent lever is r
    s = SphereGeometry(0.01)
    assert lever_terms(s, s.inertia(1000.0))[0] == 0.0


def test_unstable_dt_is_refused_by_check_and_run_with_one_line(tmp_path):
    scene = tmp_path / "drop.toml"
    scene.write_text(drop_toml(dt=1e-3))
    r = pancoat("check", str(scene))
    assert r.returncode == 2
    line = r.stderr.strip()
    assert "\n" not in line and line.startswith("run.dt = 0.001") and "--force" in line
    assert "UNSTABLE" in r.stdout
    out = tmp_path / "o.h5"
    r = pancoat("run", str(scene), "-o", str(out), "--quiet")
    assert r.returncode == 2 and r.stderr.strip().startswith("run.dt = 0.001") and not out.exists()
    assert pancoat("check", str(scene), "--force").returncode == 0


def test_check_json_and_drum_froude(make_scene):
    scene = make_scene("drum.toml", particles=sphere(0.008) | {"count": 10},
                       drum={"diameter": 0.29, "width": 0.05, "speed_rpm": 60})
    r = pancoat("check", str(scene), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["froude"] == pytest.approx((2 * math.pi) ** 2 * 0.145 / 9.81)
    # 60 rpm is 76 % of this drum's critical speed 78.55 rpm: fast cataracting, not yet
    # centrifuging by the Froude criterion (Fr >= 1, docs/physics.md)
    assert d["regime"].startswith("cataracting") and "78.55 rpm" in d["regime"]
    r = pancoat("check", str(scene), "--json", "--set", "drum.speed_rpm=90")
    assert json.loads(r.stdout)["regime"].startswith("centrifuging")
    assert d["stable"] and d["margin"] > 1 and d["binding"] == "sphere-sphere tangential"


def test_liquid_dashpot_limit_is_the_liquid_models_and_does_not_bind():
    from pancoat.core.simulation import liquid_stiffness
    sc = load_scene(scene_path("wet_drop.toml"))
    chk = check_scene(sc)
    liq = [l for l in chk.limits if l.interaction.startswith("liquid dashpot")]
    assert len(liq) == 1 and not liq[0].binds
    assert liq[0].dt_critical == liquid_stiffness(sc).explicit_limit
    # 30,960 cP with S_c = 0.1 um: an explicit dashpot would need dt 1000x below auto; the
    # check still passes (exact per-bridge integration) with the spring as the limit, and
    # the run at dt = auto stays finite and never speeds up
    thick = load_scene(scene_path("wet_drop.toml"),
                       overrides=("liquid.viscosity=30.96", "liquid.limiting_separation=1e-7"))
    chk = check_scene(thick)
    liq = next(l for l in chk.limits if l.interaction.startswith("liquid dashpot"))
    assert liq.dt_critical < chk.dt / 100 and chk.stable and "normal" in chk.binding.interaction
    from pancoat.core.simulation import Simulation
    sim = Simulation(thick)
    v0 = float(np.linalg.norm(sim.state["velocity"][1]))
    vmax = 0.0
    for _ in range(int(round(thick.run.duration / sim.dt)) // 100):
        sim.run(100)
        vmax = max(vmax, float(np.linalg.norm(sim.state["velocity"][1])))
    assert np.all(np.isfinite(sim.state["position"])) and vmax <= v0 * 1.01
    dry = check_scene(load_scene(scene_path("two_tablets_table43.toml")))
    assert not any(l.interaction.startswith("liquid") for l in dry.limits)
