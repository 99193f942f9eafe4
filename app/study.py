"""``pancoat study thesis-drum [--quick] [-o DIR] [--jobs N]``: the dissertation's drum
results (Song 2006, Sec. 4.6; docs/physics.md §6) rerun and put beside its numbers.

Runs the bundled ``thesis_*`` and ``drum_*_1500`` scenes in parallel through the batch
driver of ``pancoat sweep`` (:func:`pancoat.sweep.run_cases`: a local Dask cluster of
``--jobs`` worker processes, each engine single-threaded), analyses each with
:mod:`pancoat.core.analysis`, and writes ``DIR/report.md`` with PNGs.  ``--quick`` runs a labelled reduced version: drums a third
as wide (a third of the particles), 3 s of rotation, and polystyrene 1000x softer (a
32x longer Hertz contact time, so a 32x larger dt = auto; overlaps stay near 2 % of d);
everything else is the scene's own.
Runs go to ``DIR/runs/NAME.h5``; ``--reuse`` keeps complete ones of the same scene.  Ctrl-C
stops the runs (their files stay readable, complete = false); the report is still written
from the runs that finished.
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pancoat.console import EXIT_INPUT, EXIT_INTERRUPTED, EXIT_NUMERICAL, EXIT_OK
from pancoat.resources import SCENES  # (bundled scenes, in a checkout or a wheel)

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
    from pancoat.core.simulation import choose_dt, particle_count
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


def _status(row: dict) -> str:
    """A finished case's row (:func:`pancoat.sweep.run_case`) as the report words it."""
    if row.get("status") == "done":
        return "ok"
    return row.get("error") or str(row.get("status"))


def main(args) -> int:
    from pancoat import sweep
    from pancoat.core.scene import SceneError
    from pancoat.core.simulation import particle_count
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
    missing = sweep._missing_dependency()
    if missing:
        print(f"pancoat study: needs {missing}, which is not installed; {sweep.CLUSTER_EXTRA}", file=sys.stderr)
        return EXIT_INPUT
    out = Path(args.output).absolute()
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    n_jobs = max(1, args.jobs or os.cpu_count() or 1)
    t_start = time.perf_counter()
    todo, results, scenes = [], {}, {}
    for c, sc, ov, cost in jobs_plan:
        toml = sc.to_toml()
        if getattr(args, "reuse", False) and sweep.run_is_complete(runs / f"{c.name}.h5", toml):
            results[c.name] = dict(name=c.name, status="reused", wall=math.nan)
            continue
        scenes[c.name] = sc
        todo.append((cost * (RATE_GUESS["sphere"] / RATE_GUESS.get(sc.particles.shape, 1e6)),
                     sweep.Case(len(todo), c.name, {}, tuple(ov), toml)))
    todo.sort(key=lambda t: -t[0])                         # longest first: Dask starts them in this order
    total = sum(t[0] for t in todo) or 1.0
    est = total / RATE_GUESS["sphere"] / min(n_jobs, max(1, len(todo)))
    label = "QUICK (reduced) version" if quick else "full version"
    print(f"pancoat study thesis-drum, {label}: {len(jobs_plan)} cases, {len(todo)} to run on "
          f"{n_jobs} processes (guessed {est / 60:.0f} min)", file=sys.stderr)
    for _, case in todo:
        sc = scenes[case.name]
        print(f"  {case.name:<24} {particle_count(sc):>6} {sc.particles.shape}s  {sc.run.duration:g} s rotation",
              file=sys.stderr)
    status = EXIT_OK
    finished = 0

    def on_row(case, row):
        nonlocal finished, status
        finished += 1
        wall = float(row.get("wall_time", math.nan))
        n, steps = row.get("particles", 0), row.get("steps", 0)
        results[case.name] = dict(name=case.name, status=_status(row), wall=wall, n=n, steps=steps,
                                  shape=scenes[case.name].particles.shape)
        rate = n * steps / wall if wall > 0 else math.nan
        print(f"[{finished}/{len(todo)}] {case.name}: {results[case.name]['status']}, {n} "
              f"{scenes[case.name].particles.shape}s, {wall:.0f} s wall, {rate / 1e6:.2f} M particle-steps/s; "
              f"elapsed {(time.perf_counter() - t_start) / 60:.1f} min", file=sys.stderr)
        if row.get("status") != "done":
            status = EXIT_NUMERICAL

    if todo:
        interrupted = sweep.run_cases([case for _, case in todo], runs, {}, on_row=on_row, workers=n_jobs,
                                      stream=sys.stderr, label="study")
        if interrupted:
            print("pancoat study: interrupted; writing the report from the runs that finished",
                  file=sys.stderr)
            status = EXIT_INTERRUPTED
    wall = time.perf_counter() - t_start
    from pancoat import study_report
    path = study_report.write(out, [c for c, *_ in jobs_plan], results, quick=quick, wall=wall,
                              jobs=n_jobs, overrides={c.name: ov for c, _, ov, _ in jobs_plan})
    print(f"pancoat study: report {path} ({wall / 60:.1f} min wall)", file=sys.stderr)
    return status
