"""[output]: frames write only the fields asked for, at the interval asked for."""
import h5py
import numpy as np
import pytest

from factories import pancoat, scene_toml, sphere
from pancoat.core.io import RunWriter, read_run
from pancoat.core.runner import run_chunks
from pancoat.core.scene import FRAME_FIELDS, SceneError, load_scene
from pancoat.core.simulation import Simulation

DRUM = scene_toml(run={"duration": 0.01, "output_interval": 0.005, "dt": 1e-5},
                  particles=sphere(0.008) | {"count": 5},
                  drum={"diameter": 0.1, "width": 0.03, "speed_rpm": 10, "settle_time": 0.0})


def scene(output=""):
    """Five spheres in a small drum, with an [output] table (TOML text) or none."""
    return load_scene(DRUM + output + "\n")


def run_to(tmp_path, output):
    sc = scene(output)
    sim = Simulation(sc)
    path = tmp_path / "o.h5"
    with RunWriter(path, sim, "test") as w:
        for _ in run_chunks(sim, w):
            pass
        w.close(complete=True)
    return sc, path


def test_default_writes_all_fields(tmp_path):
    sc, path = run_to(tmp_path, "")
    assert sc.output.fields == FRAME_FIELDS
    d = read_run(path)
    assert all(k in d["frames"] for k in FRAME_FIELDS)
    assert d["frames"]["time"].shape == (3,)


def test_only_the_asked_fields_at_the_asked_interval(tmp_path):
    sc, path = run_to(tmp_path, '[output]\nfields = ["velocity", "position"]\ninterval = 0.001')
    assert sc.output.fields == ("position", "velocity")        # stored in the canonical order
    d = read_run(path)
    fr = d["frames"]
    assert set(fr) == {"time", "drum_angle", "position", "velocity"}
    assert fr["time"] == pytest.approx(np.arange(11) * 1e-3)
    assert fr["position"].shape == (11, 5, 3) and np.all(np.isfinite(fr["position"]))
    assert list(d["frames_attrs"]["fields"]) == ["position", "velocity"]
    assert d["energy"]["kinetic"].shape == (11,)


def test_no_fields_and_info_copes(tmp_path):
    _, path = run_to(tmp_path, "[output]\nfields = []")
    with h5py.File(path) as f:
        assert "position" not in f["frames"] and f["frames/time"].shape == (3,)
    r = pancoat("info", str(path))
    assert r.returncode == 0, r.stderr
    assert "5 spheres, 3 frames" in r.stdout and "frame fields: none" in r.stdout


@pytest.mark.parametrize("output, key", [
    ('[output]\nfields = ["positions"]', "output.fields"),
    ('[output]\nfields = ["position", "position"]', "output.fields"),
    ('[output]\nfields = "position"', "output.fields"),
    ("[output]\ninterval = 1.0", "output.interval"),
    ("[output]\ninterval = 1e-6", "output.interval"),
    ("[output]\nevery = 2", "output.every"),
])
def test_bad_output_is_refused_naming_the_key(output, key):
    with pytest.raises(SceneError) as err:
        scene(output)
    assert err.value.key == key
    assert "\n" not in str(err.value)


def test_output_round_trips_through_to_toml():
    sc = scene('[output]\nfields = ["orientation"]\ninterval = 0.002')
    assert load_scene(sc.to_toml()) == sc


def test_frames_copy_only_the_fields_asked_for():
    sim = Simulation(scene())
    f = sim.frame(("position",))
    assert "position" in f and not any(k in f for k in ("orientation", "velocity", "angular_velocity"))
    assert set(FRAME_FIELDS) <= set(sim.frame())
