"""The mixing analysis through the command line, on a small real drum: `pancoat analyze`
prints the mixing lines, `--json` adds "mixing" (finite numbers, strict JSON, the drum's
keys unchanged), `--plot` writes mixing.png, `--mixing-cell` sets the cells and refuses
a size <= 0 with exit 2, and a sweep's case records the mixing scalars."""
import json
import math

import pytest

from pancoat import sweep_summary

from factories import pancoat, scene_toml, sphere

#: about 230 spheres in a 12 cm drum at 30 rpm: 0.3 s of turning after the settle
SCENE = scene_toml(run={"duration": 0.3, "dt": 1e-5, "output_interval": 0.02},
                   particles=sphere(0.008),
                   drum={"diameter": 0.12, "width": 0.04, "speed_rpm": 30, "fill_fraction": 0.3})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("mix")
    scene, out = d / "drum.toml", d / "drum.h5"
    scene.write_text(SCENE)
    res = pancoat("run", str(scene), "-o", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    return d, out


def finite(v):
    return isinstance(v, (int, float)) and math.isfinite(v)


def test_analyze_json_and_plot_report_the_mixing(run):
    d, out = run
    res = pancoat("analyze", str(out), "--json", "--plot", str(d / "plots"))
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert "angle_mean" in doc and "warnings" in doc          # the drum analysis stays at the top level
    m = doc["mixing"]
    assert m["cell_size"] == pytest.approx(3 * 0.008)        # 3 bounding diameters of the sphere
    assert m["colouring_time"] == pytest.approx(doc["rotation_start"])
    assert "start of rotation" in m["colouring_rule"]
    frames_turning = sum(1 for t in doc["time"] if t >= doc["rotation_start"] - 1e-9)
    for kind in ("axial", "side"):
        c = m["colourings"][kind]
        assert len(c["time"]) == len(c["lacey"]) == frames_turning
        assert all(finite(v) for v in c["lacey"]) and abs(c["lacey"][0]) < 1e-9
        assert max(c["lacey"]) > 0.05                         # the drum turning mixes it
        assert c["t90"] is None or finite(c["t90"])
    a = m["axial_dispersion"]
    assert finite(a["D"]) and a["D"] > 0 and finite(a["D_err"]) and a["D_err"] > 0
    assert len(a["fit_range"]) == 2 and 0 < a["fit_range"][0] < a["fit_range"][1]
    assert any(p.endswith("mixing.png") for p in doc["plots"])
    assert (d / "plots" / "mixing.png").stat().st_size > 10_000


def test_analyze_text_and_the_cell_option(run):
    _, out = run
    res = pancoat("analyze", str(out), "--mixing-cell", "16")
    assert res.returncode == 0, res.stderr
    assert "mixing:" in res.stdout and "cubes of side 16 mm (as asked)" in res.stdout
    assert "axial dispersion D = " in res.stdout and "mm^2/s" in res.stdout
    for bad in ("0", "-3", "nan"):
        res = pancoat("analyze", str(out), "--mixing-cell", bad)
        assert res.returncode == 2 and "--mixing-cell" in res.stderr and res.stderr.count("\n") == 1, bad
        assert res.stdout == ""


def test_a_sweep_case_records_the_mixing_scalars(run):
    _, out = run
    row, note = sweep_summary.case_outputs(out)
    assert note == ""
    assert finite(row["mixing.axial_dispersion"]) and row["mixing.axial_dispersion"] > 0
    for key in ("mixing.t90_axial", "mixing.t90_side"):
        assert key in row and (row[key] is None or finite(row[key]))
    assert sweep_summary.UNITS["mixing.axial_dispersion"] == "m^2/s"
