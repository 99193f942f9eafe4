"""The coating through the command line: `pancoat run --explain` names the spray stage,
`pancoat analyze` reports the coating (text, --json under "coating", --plot), a sweep's
case records the coating scalars, and `pancoat study coating` plans its cases."""
import json
import math

import pytest

from pancoat import study_coating, sweep_summary

from factories import TABLET_8MM, pancoat, scene_toml, table

GUN = {"rate": 3.3e-4, "solids_fraction": 0.15, "gun_to_bed": 0.03, "start": "settled",
       "half_angles_deg": [25, 8]}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("coat")
    text = scene_toml(run={"duration": 0.4, "output_interval": 0.02},
                      material={"density": 1200.0, "loading_stiffness": 2.918e3},
                      particles=TABLET_8MM | {"count": 60},
                      drum={"diameter": 0.08, "width": 0.03, "speed_rpm": 30.0, "settle_time": 0.1})
    text += table("spray", GUN, array=True) + table("spray", GUN | {"rate": 6.6e-4}, array=True)
    scene = d / "coat.toml"
    scene.write_text(text)
    out = d / "coat.h5"
    res = pancoat("run", str(scene), "-o", str(out), "--quiet", "--explain")
    assert res.returncode == 0, res.stderr
    return d, scene, out, res


def test_explain_prints_both_guns_and_the_rays(run):
    _, _, _, res = run
    text = res.stdout + res.stderr
    assert "between steps: spray" in text
    # the second gun sprays twice the solids, so it casts twice the rays of the same mass
    lines = [ln for ln in text.splitlines() if ln.strip().startswith("gun ")]
    assert len(lines) == 2
    r0, r1 = (int(ln.split(";")[-1].split()[0]) for ln in lines)
    assert abs(r1 - 2 * r0) <= 1


@pytest.mark.slow          # about 20 s: analyze with every plot, twice
def test_analyze_reports_the_coating_in_text_json_and_plots(run):
    d, _, out, _ = run
    res = pancoat("analyze", str(out))
    assert res.returncode == 0, res.stderr
    assert "coating:" in res.stdout and "band/cap per area" in res.stdout and "balance residual" in res.stdout
    res = pancoat("analyze", str(out), "--json", "--plot", str(d / "plots"))
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert "angle_mean" in doc                     # the drum analysis stays at the top level
    c = doc["coating"]
    assert c["n_particles"] == 60 and len(c["nozzles"]) == 2
    assert c["emitted"] > 0 and abs(c["mass_balance_residual"]) <= 1e-12 * c["emitted"]
    assert 0 < c["deposited"] <= c["emitted"] and 0 <= c["spray_loss"] < 1
    assert c["band_cap_ratio"] is not None and c["band_cap_ratio"] > 0
    names = {p.rsplit("/", 1)[-1] for p in doc["plots"]}
    assert {"coating_cov_time.png", "coating_surface_map.png", "coating_passes.png"} <= names


def test_a_sweep_case_records_the_coating_scalars(run):
    _, _, out, _ = run
    row, note = sweep_summary.case_outputs(out)
    assert note == ""
    for key in ("coating.cov_final", "coating.cov_sqrt_t", "coating.band_cap_ratio", "coating.spray_loss"):
        assert key in row and row[key] is not None and math.isfinite(row[key]), key


def test_the_coating_study_plans_its_cases_with_the_convergence_case_at_4x():
    cases = study_coating.plan(quick=True)
    names = [c.name for c, _, _ in cases]
    assert names[0] == "base" and "converged" in names and "speed_30rpm" in names
    by = {c.name: (sc, ov) for c, sc, ov in cases}
    from pancoat.core.simulation import Simulation
    base, conv = Simulation(by["base"][0]).coater, Simulation(by["converged"][0]).coater
    assert min(conv.rays) == 4 * min(base.rays)
    assert conv.interval == pytest.approx(base.interval / 4, rel=0.01)
    assert by["speed_30rpm"][0].drum.speed_rpm == 30.0
