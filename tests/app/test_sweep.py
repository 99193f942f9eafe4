"""``pancoat sweep``: validation before running, Dask execution, retries, resume, identity.

The sweeps run tiny sphere drums (30 spheres, 0.1 s simulated with no settling phase:
well under a second of engine time per case) on LocalClusters of two single-threaded worker processes.
"""
import csv
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from factories import ROOT, pancoat, scene_path, scene_toml, sphere

# the cluster extra (`make test` installs it); without it pancoat sweep cannot run at all
pytest.importorskip("distributed", reason="the cluster extra is not installed: pip install -e '.[cluster]'")

from pancoat.sweep import SweepError, case_name, load_sweep  # noqa: E402

PY = sys.executable

BASE = scene_toml(run={"duration": 0.1, "output_interval": 0.01},
                  particles=sphere(0.006) | {"count": 30},
                  drum={"diameter": 0.06, "width": 0.02, "speed_rpm": 10, "settle_time": 0.0})

FOUR = """
scene = "base.toml"
mode = "product"
[axes]
"drum.speed_rpm" = [5, 20]
"material.friction" = [0.3, 0.5]
"""


def write(dirpath, name, text):
    p = dirpath / name
    p.write_text(text)
    return p


def rows_of(csv_path):
    with open(csv_path, newline="") as f:
        return {r["case"]: r for r in csv.DictReader(f)}


def json_of(r):
    import json
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def four_case(tmp_path_factory):
    """The 4-case sweep, run once on the default LocalCluster."""
    d = tmp_path_factory.mktemp("four")
    write(d, "base.toml", BASE)
    sweep = write(d, "four.toml", FOUR)
    out = d / "out"
    t0 = time.monotonic()
    r = pancoat("sweep", str(sweep), "-o", str(out), "--workers", "2", "--json")
    return d, sweep, out, r, time.monotonic() - t0


# ------------------------------------------------------------------ validation
def test_bad_axis_key_is_refused_before_anything_runs(tmp_path):
    write(tmp_path, "base.toml", BASE)
    sweep = write(tmp_path, "bad.toml", FOUR.replace('"material.friction"', '"material.frction"'))
    out = tmp_path / "out"
    r = pancoat("sweep", str(sweep), "-o", str(out))
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    assert "case 1 of 4" in lines[0] and "material.frction" in lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_a_bad_value_in_a_later_case_names_that_case(tmp_path):
    write(tmp_path, "base.toml", BASE.replace("count = 30", "").replace("speed_rpm = 10", "speed_rpm = 10\nfill_fraction = 0.2"))
    sweep = write(tmp_path, "s.toml", 'scene = "base.toml"\n[axes]\n"drum.fill_fraction" = [0.1, 0.3, 1.5]\n')
    with pytest.raises(SweepError) as e:
        load_sweep(sweep)
    msg = str(e.value)
    assert "case 3 of 3" in msg and "drum.fill_fraction" in msg and "\n" not in msg


@pytest.mark.parametrize("body,needle", [
    ('scene = "base.toml"\nmode = "zip"\n[axes]\n"drum.speed_rpm" = [1, 2]\n"material.friction" = [0.1]\n',
     "same number of values"),
    ('scene = "base.toml"\n[axes]\n"drum.speed_rpm" = [1, 1]\n', "appears twice"),
    ('scene = "base.toml"\n[axes]\n"drum.speed_rpm" = []\n', "non-empty list"),
    ('scene = "base.toml"\nmode = "grid"\n[axes]\n"drum.speed_rpm" = [1]\n', "mode"),
    ('scene = "base.toml"\nextra = 1\n[axes]\n"drum.speed_rpm" = [1]\n', "extra: unknown key"),
    ('scene = "missing.toml"\n[axes]\n"drum.speed_rpm" = [1]\n', "cannot read"),
    ('scene = "base.toml"\n', "axes"),
])
def test_malformed_sweeps_are_one_line_errors(tmp_path, body, needle):
    write(tmp_path, "base.toml", BASE)
    with pytest.raises(SweepError) as e:
        load_sweep(write(tmp_path, "s.toml", body))
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_inline_scene_table_gives_the_same_cases_as_a_scene_file(tmp_path):
    write(tmp_path, "base.toml", BASE)
    from_file = load_sweep(write(tmp_path, "a.toml", FOUR))
    inline = "mode = \"product\"\n[axes]\n\"drum.speed_rpm\" = [5, 20]\n\"material.friction\" = [0.3, 0.5]\n"
    inline += "\n".join(("[scene." + line[1:]) if line.startswith("[") else line for line in BASE.splitlines())
    from_table = load_sweep(write(tmp_path, "b.toml", inline))
    assert [c.name for c in from_file.cases] == [c.name for c in from_table.cases]
    assert [c.scene_toml for c in from_file.cases] == [c.scene_toml for c in from_table.cases]
    # product order: the last axis varies fastest; every engine single-threaded
    assert [c.params for c in from_file.cases][:2] == [{"drum.speed_rpm": 5, "material.friction": 0.3},
                                                       {"drum.speed_rpm": 5, "material.friction": 0.5}]
    assert all("threads = 1" in c.scene_toml for c in from_file.cases)


def test_case_names_are_deterministic_and_file_safe():
    assert case_name({"drum.speed_rpm": 6, "material.friction": 0.3}) == "drum.speed_rpm=6__material.friction=0.3"
    assert case_name({"particles.shape": "sphere"}) == "particles.shape=sphere"
    assert "/" not in case_name({"x": "a/b c"})
    long = case_name({f"k{i}": 1.0 / 3 for i in range(10)})
    assert len(long) <= 120 and long == case_name({f"k{i}": 1.0 / 3 for i in range(10)})


# ---------------------------------------------------------------- running
def test_four_case_sweep_writes_cases_table_and_plots(four_case):
    d, sweep, out, r, wall = four_case
    assert r.returncode == 0, r.stderr
    assert "ETA" in r.stderr
    result = json_of(r)
    assert (result["ran"], result["skipped"], result["failed"]) == (4, 0, 0)
    rows = rows_of(out / "summary.csv")
    assert len(rows) == 4
    for name, row in rows.items():
        assert row["status"] == "done"
        with h5py.File(out / "cases" / f"{name}.h5", "r") as f:
            assert bool(f.attrs["complete"])
            assert f["frames/time"].shape[0] == 11
            assert float(row["final_kinetic_energy [J]"]) == pytest.approx(float(f["energy/kinetic"][-1]), rel=1e-15)
        # the analysis outputs are the drum's own: Froude = omega^2 R / g
        omega = float(row["drum.speed_rpm"]) * 2 * math.pi / 60
        assert float(row["froude"]) == pytest.approx(omega ** 2 * 0.03 / 9.81, rel=1e-9)
        assert row["regime"]
    # a faster drum carries the spheres faster: more kinetic energy at the end
    ke = {(float(r["drum.speed_rpm"]), float(r["material.friction"])): float(r["final_kinetic_energy [J]"])
          for r in rows.values()}
    assert ke[(20.0, 0.3)] > ke[(5.0, 0.3)] and ke[(20.0, 0.5)] > ke[(5.0, 0.5)]
    with h5py.File(out / "summary.h5", "r") as f:
        assert sorted(f["case"].asstr()[()]) == sorted(rows)
        assert np.allclose(sorted(f["parameters/drum.speed_rpm"][()]), [5, 5, 20, 20])
        assert f["outputs/final_kinetic_energy"].attrs["unit"] == "J"
    plots = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert "final_kinetic_energy_vs_drum.speed_rpm.png" in plots
    assert "froude_vs_material.friction.png" in plots
    assert all((out / "plots" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in plots)


def test_a_sweep_case_equals_the_same_case_run_alone(four_case, tmp_path):
    d, sweep, out, r, _ = four_case
    assert r.returncode == 0, r.stderr
    name = "drum.speed_rpm=20__material.friction=0.5"
    alone = tmp_path / "alone.h5"
    r1 = pancoat("run", str(d / "base.toml"), "-o", str(alone), "--quiet",
                 "--set", "drum.speed_rpm=20", "--set", "material.friction=0.5")
    assert r1.returncode == 0, r1.stderr
    with h5py.File(alone, "r") as a, h5py.File(out / "cases" / f"{name}.h5", "r") as b:
        for key in ("position", "orientation", "velocity", "angular_velocity"):
            assert np.array_equal(a["frames/" + key][()], b["frames/" + key][()]), key
        assert a.attrs["steps"] == b.attrs["steps"]


def test_resume_runs_only_what_is_not_done(four_case, tmp_path):
    d, sweep, out, r, _ = four_case
    assert r.returncode == 0, r.stderr
    out2 = tmp_path / "out"
    shutil.copytree(out, out2)
    names = sorted(rows_of(out2 / "summary.csv"))
    no_row, no_file = names[0], names[1]
    kept = names[2:]
    lines = (out2 / "summary.csv").read_text().splitlines(keepends=True)
    (out2 / "summary.csv").write_text("".join(l for l in lines if not l.startswith(no_row + ",")))
    (out2 / "cases" / f"{no_file}.h5").unlink()
    before = {n: (out2 / "cases" / f"{n}.h5").stat().st_mtime_ns for n in kept}
    r2 = pancoat("sweep", str(sweep), "-o", str(out2), "--workers", "2", "--json", "--quiet")
    assert r2.returncode == 0, r2.stderr
    res = json_of(r2)
    assert (res["ran"], res["skipped"]) == (2, 2)
    assert {n: (out2 / "cases" / f"{n}.h5").stat().st_mtime_ns for n in kept} == before
    assert set(rows_of(out2 / "summary.csv")) == set(names)
    # everything done now: nothing runs, no cluster is started.  The cases phase's wall time
    # against the same machine's run of two cases on a cluster (a fixed bound fails on a
    # loaded machine): starting a cluster alone takes seconds.
    r3 = pancoat("sweep", str(sweep), "-o", str(out2), "--json", "--quiet")
    assert r3.returncode == 0 and (json_of(r3)["ran"], json_of(r3)["skipped"]) == (0, 4)
    assert json_of(r3)["wall_seconds"] < 0.1 * res["wall_seconds"], (json_of(r3)["wall_seconds"], res["wall_seconds"])


def test_results_of_another_sweep_are_not_mistaken_for_this_one(four_case, tmp_path):
    d, sweep, out, r, _ = four_case
    out2 = tmp_path / "out"
    shutil.copytree(out, out2)
    other = write(d, "other.toml", FOUR.replace('scene = "base.toml"', 'scene = "base.toml"\nset = ["run.seed=7"]'))
    r2 = pancoat("sweep", str(other), "-o", str(out2))
    assert r2.returncode == 2 and "different scene" in r2.stderr


def test_a_failing_case_is_recorded_and_the_others_finish(tmp_path):
    write(tmp_path, "base.toml", BASE)
    sweep = write(tmp_path, "f.toml", 'scene = "base.toml"\nmode = "zip"\nset = ["run.duration=0.15"]\n'
                                      '[axes]\n"run.dt" = ["auto", 1e-4]\n"drum.speed_rpm" = [5, 10]\n')
    out = tmp_path / "out"
    r = pancoat("sweep", str(sweep), "-o", str(out), "--workers", "2", "--json")
    assert r.returncode == 3, r.stderr
    rows = rows_of(out / "summary.csv")
    ok, bad = rows["run.dt=auto__drum.speed_rpm=5"], rows["run.dt=0.0001__drum.speed_rpm=10"]
    assert ok["status"] == "done" and ok["exit_code"] == "0"
    assert bad["status"] == "failed" and bad["exit_code"] == "3" and "run.dt" in bad["error"]
    with h5py.File(out / "cases" / "run.dt=0.0001__drum.speed_rpm=10.h5", "r") as f:
        assert not bool(f.attrs["complete"]) and np.all(np.isfinite(f["frames/position"][()]))


@pytest.mark.slow
def test_sweep_survives_a_killed_worker(tmp_path):
    """A worker killed mid-case: Dask reruns that case elsewhere; the result is unchanged."""
    from distributed import Client, LocalCluster
    write(tmp_path, "base.toml", BASE)
    sweep = write(tmp_path, "k.toml", FOUR.replace('mode = "product"', 'set = ["run.duration=0.6"]'))
    out = tmp_path / "out"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        p = subprocess.Popen([PY, "-m", "pancoat", "sweep", str(sweep), "-o", str(out), "--json", "--quiet",
                              "--scheduler", cluster.scheduler_address],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        victim, deadline = None, time.monotonic() + 60
        while victim is None and time.monotonic() < deadline and p.poll() is None:
            busy = {w: ts for w, ts in client.processing().items() if ts}
            if busy:
                victim = next(iter(busy))
                key = next(iter(busy[victim]))
            time.sleep(0.05)
        assert victim is not None, "no case ever ran"
        case = load_sweep(sweep).cases[int(str(key).rsplit("-", 1)[1])]
        # into the case: its file is being written
        started = out / "cases" / f"{case.name}.h5"
        while not started.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert started.exists(), "the case never opened its file"
        pid = client.run(os.getpid, workers=[victim])[victim]
        os.kill(pid, signal.SIGKILL)
        table = out / "summary.csv"
        assert case.name not in (rows_of(table) if table.exists() else {}), "killed after the case had finished"
        stdout, stderr = p.communicate(timeout=180)
    assert p.returncode == 0, stderr
    res = __import__("json").loads(stdout)
    assert res["failed"] == 0 and res["ran"] == 4
    rows = rows_of(out / "summary.csv")
    assert all(r["status"] == "done" for r in rows.values())
    # the killed case, rerun, equals the same case run alone
    alone = tmp_path / "alone.h5"
    r1 = pancoat("run", str(tmp_path / "base.toml"), "-o", str(alone), "--quiet",
                 *[a for o in case.overrides for a in ("--set", o)])
    assert r1.returncode == 0, r1.stderr
    with h5py.File(alone, "r") as a, h5py.File(out / "cases" / f"{case.name}.h5", "r") as b:
        assert bool(b.attrs["complete"])
        assert np.array_equal(a["frames/position"][()], b["frames/position"][()])


@pytest.mark.slow
@pytest.mark.parametrize("inherited", [signal.SIG_DFL, signal.SIG_IGN], ids=["sigint-default", "sigint-ignored"])
def test_ctrl_c_keeps_finished_cases_and_resumes(tmp_path, inherited):
    # sigint-ignored: started as `nohup pancoat sweep ... &` from a script (or a CI runner)
    # starts it, with SIGINT inherited ignored; the sweep must still stop on it
    write(tmp_path, "base.toml", BASE)
    # two short cases finish first; the two long ones are running when Ctrl-C comes
    sweep = write(tmp_path, "c.toml", 'scene = "base.toml"\nmode = "zip"\n[axes]\n'
                                      '"drum.speed_rpm" = [4, 8, 12, 16]\n"run.duration" = [0.05, 0.06, 1.0, 1.1]\n')
    out = tmp_path / "out"
    p = subprocess.Popen([PY, "-m", "pancoat", "sweep", str(sweep), "-o", str(out), "--workers", "2"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, inherited))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(rows_of(out / "summary.csv") if (out / "summary.csv").exists() else ()) < 1:
        time.sleep(0.1)
    os.killpg(p.pid, signal.SIGINT)         # as a terminal's Ctrl-C: the whole group
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    kept = rows_of(out / "summary.csv")
    assert 1 <= len(kept) < 4 and all(r["status"] == "done" for r in kept.values())
    stopped = out / "cases" / "drum.speed_rpm=16__run.duration=1.1.h5"
    assert stopped.name[:-3] not in kept
    if stopped.exists():                # it had started: closed cleanly, marked incomplete
        with h5py.File(stopped, "r") as f:
            assert not bool(f.attrs["complete"]) and f["frames/time"].shape[0] >= 1
    if inherited == signal.SIG_IGN:
        return       # what is left is what sigint-default leaves, and its resume is checked there
    r = pancoat("sweep", str(sweep), "-o", str(out), "--workers", "2", "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    assert json_of(r)["skipped"] == len(kept) and json_of(r)["ran"] == 4 - len(kept)


def test_pancoat_run_imports_no_dask(tmp_path):
    scene = write(tmp_path, "base.toml", BASE)
    code = ("import sys\nfrom pancoat.cli import main\n"
            f"rc = main(['run', {str(scene)!r}, '-o', {str(tmp_path / 'r.h5')!r}, '--quiet'])\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')]\n"
            "print('BAD', bad)\nsys.exit(rc or (1 if bad else 0))\n")
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and "BAD []" in r.stdout, r.stdout + r.stderr


def test_bundled_sweeps_validate():
    import glob
    files = glob.glob(os.path.join(ROOT, "resources", "sweeps", "*.toml"))
    assert files
    for f in files:
        assert load_sweep(f).cases


def test_a_scene_without_a_drum_records_the_basic_outputs(tmp_path):
    """Collision scenes have no drum analysis; their row still says what the run did."""
    from pancoat.core.io import RunWriter
    from pancoat.core.runner import run_chunks
    from pancoat.core.scene import load_scene
    from pancoat.core.simulation import Simulation
    from pancoat.sweep_summary import case_outputs
    scene = load_scene(scene_path("drop_on_floor.toml"), overrides=["run.duration=0.01"])
    sim = Simulation(scene)
    path = tmp_path / "drop.h5"
    writer = RunWriter(path, sim, "test")
    for _ in run_chunks(sim, writer):
        pass
    writer.close(complete=True)
    out, note = case_outputs(path)
    assert note == ""
    assert out["particles"] == 1 and out["frames"] == 11 and out["steps"] == sim.step
    assert out["final_time"] == pytest.approx(0.01)
    # free fall from rest for 10 ms (the tablet is 1 cm above the floor): KE = m v^2 / 2
    # with the leapfrog's half-step velocity v(t - dt/2) = g (t - dt/2)
    m = float(sim.state["mass"][0])
    assert out["final_kinetic_energy"] == pytest.approx(0.5 * m * (9.81 * (0.01 - sim.dt / 2)) ** 2, rel=1e-9)
    assert "froude" not in out and "angle_mean" not in out
