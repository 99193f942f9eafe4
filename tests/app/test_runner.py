"""The one run-to-HDF5 loop (pancoat.core.runner.run_to_file), which pancoat run, the
sweep's cases (and so the study's, which run on the sweep's batch driver), the GUI and
the convergence study's drum runs all go through: how a run ends, and what the file
says about it."""
import h5py
import pytest

from pancoat.core.runner import DONE, FAILED, INTERRUPTED, Progress, run_to_file
from pancoat.core.scene import load_scene
from pancoat.core.simulation import NumericalFailure, Simulation

from factories import scene_toml, sphere


def drum(speed_rpm=10):
    """20 spheres in a 6 cm drum, 0.04 s with a frame every 5 ms (9 frames)."""
    return scene_toml(run={"duration": 0.04, "output_interval": 0.005},
                      particles=sphere(0.006) | {"count": 20},
                      drum={"diameter": 0.06, "width": 0.02, "speed_rpm": speed_rpm, "settle_time": 0.0})


def sim_of(*overrides):
    return Simulation(load_scene(drum(), overrides=overrides))


def attrs_and_frames(path):
    with h5py.File(path, "r") as f:
        return dict(f.attrs), int(f["frames/time"].shape[0])


def test_a_run_to_its_end_is_done_and_the_file_complete(tmp_path):
    sim = sim_of()
    seen = []
    res = run_to_file(sim, tmp_path / "done.h5", "test", on_progress=seen.append)
    assert res.status == DONE and res.ok and res.message == "" and res.failure is None
    attrs, frames = attrs_and_frames(tmp_path / "done.h5")
    assert bool(attrs["complete"]) is True and "failure" not in attrs
    # one frame at t = 0, then one per output interval to the duration
    assert res.frames == frames == 1 + round(0.04 / 0.005)
    assert res.steps == attrs["steps"] == sim.step == round(0.04 / sim.dt)
    assert res.time == pytest.approx(0.04)
    assert res.wall_seconds == attrs["wall_seconds"] > 0
    assert res.engine_seconds == attrs["engine_seconds"] and 0 < res.engine_seconds <= res.wall_seconds
    assert seen and all(isinstance(p, Progress) for p in seen)
    assert [p.time for p in seen] == sorted(p.time for p in seen) and seen[-1].fraction == 1.0


def test_a_numerical_failure_is_failed_and_the_frames_before_it_kept(tmp_path):
    # dt far beyond the contact time: the run-time guard stops it (pancoat check would refuse)
    sim = sim_of("run.dt=5e-4", "run.duration=2.0", "run.output_interval=0.01")
    res = run_to_file(sim, tmp_path / "blow.h5", "test")
    assert res.status == FAILED and not res.ok
    assert isinstance(res.failure, NumericalFailure) and res.message == str(res.failure)
    assert "run.dt" in res.message
    attrs, frames = attrs_and_frames(tmp_path / "blow.h5")
    assert bool(attrs["complete"]) is False
    assert attrs["failure"] == res.message
    assert res.frames == frames >= 1
    assert res.time < 2.0


def test_a_stop_request_ends_the_run_interrupted_at_a_chunk_boundary(tmp_path):
    sim = sim_of("run.duration=100")
    seen = []
    res = run_to_file(sim, tmp_path / "stop.h5", "test", on_progress=seen.append,
                      should_stop=lambda: len(seen) >= 2)
    assert res.status == INTERRUPTED and res.message == ""
    assert len(seen) == 2 and res.steps == seen[-1].steps and res.time < 100
    attrs, frames = attrs_and_frames(tmp_path / "stop.h5")
    assert bool(attrs["complete"]) is False and "failure" not in attrs
    assert res.frames == frames >= 1 and attrs["steps"] == res.steps


def test_keyboard_interrupt_ends_the_run_interrupted_with_a_readable_file(tmp_path):
    sim = sim_of("run.duration=100")

    def ctrl_c(p):
        raise KeyboardInterrupt

    res = run_to_file(sim, tmp_path / "int.h5", "test", on_progress=ctrl_c)
    assert res.status == INTERRUPTED
    attrs, frames = attrs_and_frames(tmp_path / "int.h5")
    assert bool(attrs["complete"]) is False and res.frames == frames >= 1


def test_any_other_error_closes_the_file_incomplete_and_propagates(tmp_path):
    sim = sim_of("run.duration=100")

    def broken(p):
        raise ZeroDivisionError("in a progress callback")

    with pytest.raises(ZeroDivisionError):
        run_to_file(sim, tmp_path / "err.h5", "test", on_progress=broken)
    attrs, _ = attrs_and_frames(tmp_path / "err.h5")        # closed: readable from here
    assert bool(attrs["complete"]) is False
    assert attrs["failure"] == "ZeroDivisionError: in a progress callback"


def test_the_study_runs_its_cases_through_the_sweeps_batch_driver(tmp_path, monkeypatch, capsys):
    """pancoat study on two tiny drums: both run on the Dask driver of pancoat sweep into
    DIR/runs, the report is written, and --reuse then runs nothing."""
    pytest.importorskip("distributed")
    import argparse

    from pancoat import study
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    (scenes / "a.toml").write_text(drum())
    (scenes / "b.toml").write_text(drum(speed_rpm=20))
    monkeypatch.setattr(study, "SCENES", scenes)
    monkeypatch.setattr(study, "CASES", (study.Case("a", "a.toml", True), study.Case("b", "b.toml", True)))
    out = tmp_path / "out"
    args = argparse.Namespace(name="thesis-drum", quick=False, output=str(out), jobs=2, only=None, reuse=False)
    assert study.main(args) == 0
    err = capsys.readouterr().err
    assert "2 cases, 2 to run" in err and "study: 2/2 cases finished, 0 failed" in err
    for name in ("a", "b"):
        attrs, frames = attrs_and_frames(out / "runs" / f"{name}.h5")
        assert bool(attrs["complete"]) is True and frames == 9
    report = (out / "report.md").read_text()
    assert "`a`: overrides `run.threads=1`; status ok" in report
    assert (out / "report.json").exists()

    args.reuse = True
    assert study.main(args) == 0
    err = capsys.readouterr().err
    assert "2 cases, 0 to run" in err
    assert "`b`: overrides `run.threads=1`; status reused" in (out / "report.md").read_text()
