"""`pancoat convergence`: errors shrink with dt, every run is timed, bad input is refused."""
import json

from factories import pancoat, scene_path, scene_toml, sphere
from pancoat.core import convergence

SCENE = scene_path("two_tablets_table43.toml")
SHORT = ("run.duration=0.001",)          # the rebound is over by 0.3 ms


def test_collision_errors_shrink_with_dt_and_runs_are_timed():
    st = convergence.study(SCENE, [2e-6, 2e-5], reference_dt=5e-7, overrides=SHORT, include_auto=True)
    assert st.kind == "collision" and st.metrics == ("velocity", "spin", "energy")
    by_label = {r.label: r for r in st.rows}
    fine, coarse, auto = by_label["2e-06"], by_label["2e-05"], by_label["auto"]
    for m in ("velocity", "spin"):
        assert 0 < fine.errors[m] < coarse.errors[m], m
    # the reference is what the errors are measured against: it spins (an offset impact)
    assert sum(w * w for w in st.reference.outputs["spin"][0]) ** 0.5 > 50
    assert all(r.wall_seconds > 0 and r.steps > 0 for r in st.rows + [st.reference])
    # auto = contact time / 50 sits between the two
    assert fine.dt < auto.dt < coarse.dt


def test_cli_table_json_plot_and_a_refused_metric(tmp_path):
    js, png = tmp_path / "c.json", tmp_path / "c.png"
    r = pancoat("convergence", SCENE, "--dt", "5e-6,1e-4",
                "--reference", "1e-6", "--no-auto", "--quiet", "--json", str(js), "--plot", str(png),
                *[a for s in SHORT for a in ("--set", s)])
    assert r.returncode == 0, r.stderr
    assert "velocity err [m/s]" in r.stdout and "stability limit" in r.stdout   # 1e-4 is past it
    d = json.loads(js.read_text())
    assert [row["dt"] for row in d["rows"]] == [5e-6, 1e-4] and d["reference"]["dt"] == 1e-6
    assert png.read_bytes()[:4] == b"\x89PNG"
    r = pancoat("convergence", SCENE, "--metric", "angle")
    assert r.returncode == 2 and "angle" in r.stderr and "\n" not in r.stderr.strip()


DRUM = scene_toml(
    run={"duration": 0.3, "output_interval": 0.02},
    material={"density": 1200.0},
    particles=sphere(0.008) | {"count": 150},
    # (0.1 s of settling left the spheres moving at 22 mm/s when the drum started, which
    # the analysis flags.  With 80 spheres the surface was undefined in 7 of the 8 frames
    # of the window, so the angle came from one frame, and in another rounding of the same
    # run (an FMA build) from none: NaN.  150 spheres give a surface in every frame.)
    drum={"diameter": 0.1, "width": 0.03, "speed_rpm": 30, "settle_time": 0.2})


def test_drum_study_goes_through_the_analysis(tmp_path):
    scene = tmp_path / "drum.toml"
    scene.write_text(DRUM)
    st = convergence.study(str(scene), [1e-5, 2e-5], reference_dt=5e-6, include_auto=False)
    assert st.kind == "drum" and st.metrics == ("angle", "profile", "energy")
    ref = st.reference.outputs
    assert 5 < ref["angle"] < 60 and len(ref["profile"]) == len(ref["x_bins"]) == 20
    assert not [w for w in ref["warnings"] if "surface is undefined" in w], ref["warnings"]
    for r in st.rows:
        assert r.status == "ok" and r.wall_seconds > 0
        assert r.errors["angle"] >= 0 and r.errors["energy"] >= 0
    assert "frame-to-frame sd" in st.table()


# ----------------------------------------------------------------- --shapes
FIG418 = scene_path("multisphere_fig4_18.toml")


def test_shape_study_compares_clumps_with_the_exact_tablet():
    st = convergence.shape_study(FIG418, ["exact", 10, 26])
    assert st.kind == "collision" and st.dt == 1e-6
    assert [r.label for r in st.rows] == ["10", "26"]
    assert st.reference.label == "exact" and st.reference.status == "ok"
    # the exact tablet spins clockwise about x after the offset impact; the clumps differ
    assert st.reference.outputs["spin"][0][0] < -100
    for r in st.rows:
        assert r.status == "ok" and r.steps == st.reference.steps and r.wall_seconds > 0
        assert r.errors["spin"] > 1.0 and 0 < r.relative["velocity"] < 2
    assert "26 spheres" in st.table() and "x exact" in st.table()


def test_cli_shapes_json_plot_and_refusals(tmp_path):
    js, png = tmp_path / "s.json", tmp_path / "s.png"
    r = pancoat("convergence", FIG418, "--shapes", "exact,10",
                "--quiet", "--json", str(js), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    d = json.loads(js.read_text())
    assert d["reference"]["label"] == "exact" and [row["label"] for row in d["rows"]] == ["10"]
    assert png.read_bytes()[:4] == b"\x89PNG"
    for bad in ("exact,ten", "0", ","):
        r = pancoat("convergence", FIG418, "--shapes", bad)
        assert r.returncode == 2 and "--shapes" in r.stderr, (bad, r.stderr)
    r = pancoat("convergence", scene_path("drum_spheres_1500.toml"), "--shapes", "exact,10")
    assert r.returncode == 2 and "needs a tablet" in r.stderr
