"""``pancoat study thesis-drum [--quick] [-o DIR] [--jobs N]``: the dissertation's drum
results (Song 2006, Sec. 4.6; physics.md §6) rerun and put beside its numbers.

Runs the bundled ``thesis_*`` and ``drum_*_1500`` scenes in parallel (one process per run,
each engine single-threaded), analyses each with :mod:`pancoat.core.analysis`, and writes
``DIR/report.md`` with PNGs.  ``--quick`` runs a labelled reduced version: drums a third
as wide (a third of the particles), 3 s of rotation, and polystyrene 1000x softer (a
32x longer Hertz contact time, so a 32x larger dt = auto; overlaps stay near 2 % of d);
everything else is the scene's own.
Runs go to ``DIR/runs/NAME.h5``; ``--reuse`` keeps complete ones.  Ctrl-C stops the pool;
the report is still written from the runs that finished.
"""
from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

EXIT_OK, EXIT_INPUT, EXIT_NUMERICAL, EXIT_INTERRUPTED = 0, 2, 3, 130

from pancoat.resources import SCENES  # noqa: E402  (bundled scenes, in a checkout or a wheel)

QUICK_ROTATION = 3.0         # s of rotation
QUICK_WIDTH_FACTOR = 1.0 / 3.0
QUICK_STIFFNESS_FACTOR = 1e-3

#: rough engine rates for the ETA [particle-steps / s / core]
RATE_GUESS = {"sphere": 3.0e6, "tablet": 0.8e6}


@dataclass(frozen=True)
class Case:
    name: str
    scene: str               # file in resources/scenes
    quick: bool              # part of --quick


CASES = (
    Case("tablets_1500", "drum_tablets_1500.toml", True),
    Case("spheres_1500", "drum_spheres_1500.toml", True),
    Case("ps7.5_d58_12rpm_f0.15", "thesis_ps7p5mm_d58_12rpm_fill015.toml", True),
    Case("ps9_d58_12rpm_f0.15", "thesis_ps9mm_d58_12rpm_fill015.toml", True),
    Case("ps9_d58_12rpm_f0.20", "thesis_ps9mm_d58_12rpm_fill020.toml", False),
    Case("ps9_d58_12rpm_f0.26", "thesis_ps9mm_d58_12rpm_fill026.toml", True),
    Case("ps9_d58_12rpm_f0.25", "thesis_ps9mm_d58_12rpm_fill025.toml", False),
    Case("ps9_d29_12rpm_f0.25", "thesis_ps9mm_d29_12rpm_fill025.toml", True),
    Case("ps9_d29_6rpm_f0.15", "thesis_ps9mm_d29_6rpm_fill015.toml", False),
    Case("ps9_d29_6rpm_f0.25", "thesis_ps9mm_d29_6rpm_fill025.toml", False),
    Case("ps9_d29_6rpm_f0.35", "thesis_ps9mm_d29_6rpm_fill035.toml", True),
    Case("ps9_d29_6rpm_f0.45", "thesis_ps9mm_d29_6rpm_fill045.toml", False),
    Case("friction_0.1", "thesis_friction_mu01.toml", True),
    Case("friction_0.3", "thesis_friction_mu03.toml", False),
    Case("friction_0.5", "thesis_friction_mu05.toml", True),
    Case("friction_0.7", "thesis_friction_mu07.toml", False),
    Case("friction_0.9", "thesis_friction_mu09.toml", True),
)


def _overrides(scene, quick: bool) -> list[str]:
    """--set style overrides of the quick version (none for the full one)."""
    ov = ["run.threads=1"]
    if not quick:
        return ov
    ov.append(f"run.duration={QUICK_ROTATION!r}")
    ov.append(f"drum.width={scene.drum.width * QUICK_WIDTH_FACTOR!r}")
    if scene.particles.count is not None:
        ov.append(f"particles.count={max(1, round(scene.particles.count * QUICK_WIDTH_FACTOR))}")
    if scene.material.normal_model == "hertz":
        ov.append(f"material.youngs_modulus={scene.material.youngs_modulus * QUICK_STIFFNESS_FACTOR!r}")
    return ov


def plan(quick: bool, only=None):
    """[(case, scene, overrides, estimated particle-steps)]; raises SceneError."""
    from pancoat.core.scene import load_scene
    from pancoat.core.simulation import Simulation, choose_dt, particle_count
    out = []
    for c in CASES:
        if quick and not c.quick:
            continue
        if only and c.name not in only:
            continue
        base = load_scene(SCENES / c.scene)
        ov = _overrides(base, quick)
        sc = load_scene(SCENES / c.scene, overrides=ov)
        n = particle_count(sc)
        dt = choose_dt(sc).dt
        settle_guess = 0.6
        cost = n * (sc.run.duration + settle_guess) / dt
        out.append((c, sc, ov, cost))
    return out


def _run_one(job):
    """Worker: run one scene to DIR/runs/NAME.h5 (written as .part, renamed when complete)."""
    name, scene_path, overrides, out_path = job
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the parent stops the pool
    from pancoat import __version__
    from pancoat.core.io import RunWriter
    from pancoat.core.runner import run_chunks
    from pancoat.core.scene import load_scene
    from pancoat.core.simulation import NumericalFailure, Simulation
    scene = load_scene(scene_path, overrides=overrides)
    sim = Simulation(scene)
    part = out_path + ".part"
    writer = RunWriter(part, sim, __version__)
    t0 = time.perf_counter()
    status = "ok"
    try:
        for _ in run_chunks(sim, writer):
            pass
        writer.close(complete=True)
        os.replace(part, out_path)
    except NumericalFailure as e:
        writer.close(complete=False, failure=str(e))
        os.replace(part, out_path)
        status = f"numerical failure: {e}"
    wall = time.perf_counter() - t0
    return dict(name=name, status=status, wall=wall, n=sim.n, steps=sim.step, shape=scene.particles.shape,
                dt=sim.dt, rate=sim.n * sim.step / wall if wall > 0 else math.nan)


def _progress(path: str) -> float:
    """Share of a running run's simulated time done, from its .part file (0 if unreadable)."""
    import h5py
    try:
        with h5py.File(path, "r", locking=False) as f:
            t = f["frames/time"]
            scene_total = float(f.attrs.get("rotation_start", 0.0)) + _duration(f)
            return min(1.0, float(t[-1]) / scene_total) if t.shape[0] and scene_total > 0 else 0.0
    except (OSError, KeyError, ValueError):
        return 0.0


def _duration(f) -> float:
    import tomllib
    return float(tomllib.loads(str(f.attrs["scene"]))["run"]["duration"])


def _complete(path: str) -> bool:
    import h5py
    try:
        with h5py.File(path, "r") as f:
            return bool(f.attrs.get("complete", False))
    except OSError:
        return False


def main(args) -> int:
    from pancoat.core.scene import SceneError
    quick = bool(args.quick)
    only = set(args.only.split(",")) if getattr(args, "only", None) else None
    try:
        jobs_plan = plan(quick, only)
    except SceneError as e:
        print(f"pancoat study: {e}", file=sys.stderr)
        return EXIT_INPUT
    if not jobs_plan:
        print(f"pancoat study: no case matches --only {args.only}; cases: "
              + ", ".join(c.name for c in CASES), file=sys.stderr)
        return EXIT_INPUT
    out = Path(args.output)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    n_jobs = max(1, args.jobs or os.cpu_count() or 1)
    t_start = time.perf_counter()
    todo, results = [], {}
    for c, sc, ov, cost in jobs_plan:
        path = str(runs / f"{c.name}.h5")
        if getattr(args, "reuse", False) and _complete(path):
            results[c.name] = dict(name=c.name, status="reused", wall=math.nan)
            continue
        todo.append((cost * (RATE_GUESS["sphere"] / RATE_GUESS.get(sc.particles.shape, 1e6)),
                     (c.name, str(SCENES / c.scene), ov, path), sc))
    todo.sort(key=lambda t: -t[0])                         # longest first
    total = sum(t[0] for t in todo) or 1.0
    est = total / RATE_GUESS["sphere"] / min(n_jobs, max(1, len(todo)))
    label = "QUICK (reduced) version" if quick else "full version"
    print(f"pancoat study thesis-drum, {label}: {len(jobs_plan)} cases, {len(todo)} to run on "
          f"{n_jobs} processes (guessed {est / 60:.0f} min)", file=sys.stderr)
    for w, (name, _, ov, _), sc in todo:
        from pancoat.core.simulation import particle_count
        print(f"  {name:<24} {particle_count(sc):>6} {sc.particles.shape}s  {sc.run.duration:g} s rotation",
              file=sys.stderr)
    status = EXIT_OK
    done_cost = 0.0
    if todo:
        ctx = mp.get_context("spawn")
        pool = ctx.Pool(min(n_jobs, len(todo)), maxtasksperchild=1)
        costs = {job[0]: w for w, job, _ in todo}
        try:
            pending = {job[0]: (pool.apply_async(_run_one, (job,)), job[3]) for _, job, _ in todo}
            k, last_print = 0, time.perf_counter()
            while pending:
                time.sleep(1.0)
                for name in [n for n, (res, _) in pending.items() if res.ready()]:
                    r = pending.pop(name)[0].get()
                    k += 1
                    results[name] = r
                    done_cost += costs[name]
                    print(f"[{k}/{len(todo)}] {name}: {r['status']}, {r['n']} {r['shape']}s, "
                          f"{r['wall']:.0f} s wall, {r['rate'] / 1e6:.2f} M particle-steps/s; "
                          f"elapsed {(time.perf_counter() - t_start) / 60:.1f} min", file=sys.stderr)
                    if r["status"].startswith("numerical"):
                        status = EXIT_NUMERICAL
                if pending and time.perf_counter() - last_print > 30.0:
                    last_print = time.perf_counter()
                    # work done = finished runs + the simulated share of the running ones
                    part = {n: _progress(p + ".part") for n, (_, p) in pending.items()}
                    done = done_cost + sum(costs[n] * f for n, f in part.items())
                    el = time.perf_counter() - t_start
                    eta = el * (total - done) / done if done > 0 else math.inf
                    running = ", ".join(f"{n} {100 * f:.0f}%" for n, f in part.items() if f > 0)
                    print(f"  elapsed {el / 60:.1f} min, {100 * done / total:.0f}% done, ETA "
                          f"{eta / 60:.1f} min; running: {running or 'starting'}", file=sys.stderr)
            pool.close()
        except KeyboardInterrupt:
            pool.terminate()
            print("pancoat study: interrupted; writing the report from the runs that finished",
                  file=sys.stderr)
            status = EXIT_INTERRUPTED
        finally:
            pool.join()
    wall = time.perf_counter() - t_start
    from pancoat import study_report
    path = study_report.write(out, [c for c, *_ in jobs_plan], results, quick=quick, wall=wall,
                              jobs=n_jobs, overrides={c.name: ov for c, _, ov, _ in jobs_plan})
    print(f"pancoat study: report {path} ({wall / 60:.1f} min wall)", file=sys.stderr)
    return status
