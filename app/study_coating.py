"""``pancoat study coating [--quick] [-o DIR] [--jobs N]``: the bundled coating pan
(resources/scenes/coating_pan.toml: bi-convex tablets, two flat-fan guns) over pan
speed, batch load and spray-zone size, with one run at 4x the rays and a quarter of the
cast interval to show that the auto settings have converged.

Each case runs through the batch driver of ``pancoat sweep`` (:func:`pancoat.sweep.run_cases`)
and is analysed with :mod:`pancoat.core.coating_analysis`; ``DIR/report.md`` puts
CoV sqrt(t), the decay exponent b, the band/cap coating ratio per area and the spray loss
in one table beside the published trends, with PNGs.  ``--quick`` sprays for 4 s instead
of 10 s (labelled in the report).
"""
from __future__ import annotations

import datetime
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pancoat.console import EXIT_INPUT, EXIT_INTERRUPTED, EXIT_NUMERICAL, EXIT_OK
from pancoat.resources import SCENES

SCENE = "coating_pan.toml"
QUICK_SPRAY = 4.0            # s of spray in --quick


@dataclass(frozen=True)
class Case:
    name: str
    overrides: tuple
    what: str


def _all_guns(key: str, value) -> tuple:
    return tuple(f"spray[{i}].{key}={value}" for i in range(2))


CASES = (
    Case("base", (), "20 rpm, 270 tablets, fans 25 x 8 deg"),
    Case("speed_10rpm", ("drum.speed_rpm=10.0",), "pan speed 10 rpm"),
    Case("speed_30rpm", ("drum.speed_rpm=30.0",), "pan speed 30 rpm"),
    Case("load_190", ("particles.count=190",), "batch load 190 tablets"),
    Case("load_380", ("particles.count=380",), "batch load 380 tablets"),
    Case("wide_fans", _all_guns("half_angles_deg", "[35.0, 14.0]"), "larger spray zone: fans 35 x 14 deg"),
    # its overrides are the base's auto settings x4 and / 4, read from the base (plan)
    Case("converged", (), "base with 4x the rays per cast and a quarter of the cast interval"),
)

#: the published trends the report puts its numbers beside
REFERENCES = (
    ("CoV falls as t^-1/2 after the first passes (b = 0.5)", "Kalbag et al. 2008; Kalbag & Wassgren 2009"),
    ("CoV sqrt(t) = sqrt(mu_c (CoV_tau^2 + CoV_c^2)) from the zone's residence and cycle times",
     "Kalbag & Wassgren 2009"),
    ("CoV sqrt(t) falls with pan speed", "Kalbag et al. 2008"),
    ("CoV sqrt(t) falls with the spray-zone area", "Kalbag et al. 2008"),
    ("CoV sqrt(t) rises with the batch load", "Kalbag et al. 2008"),
    ("the band collects less coating per area than the caps (ratio < 1)", "Freireich, Ketterhagen & Wassgren 2011"),
)


def plan(quick: bool, only=None):
    """[(case, scene, overrides)]; raises SceneError."""
    from pancoat.core.scene import load_scene
    from pancoat.core.simulation import Simulation
    ov_common = ["run.threads=1"]
    if quick:
        ov_common.append(f"run.duration={QUICK_SPRAY + 1.0 + 0.75!r}")
    out = []
    for c in CASES:
        if only and c.name not in only:
            continue
        ov = list(ov_common) + list(c.overrides)
        if c.name == "converged":
            probe = Simulation(load_scene(SCENES / SCENE, overrides=ov_common))
            co = probe.coater
            ov = ov_common + [f"coating.rays={4 * min(co.rays)}", f"coating.interval={co.interval / 4!r}"]
        sc = load_scene(SCENES / SCENE, overrides=ov)
        out.append((c, sc, ov))
    return out


def main(args) -> int:
    from pancoat import sweep
    from pancoat.core.scene import SceneError
    quick = bool(args.quick)
    only = set(args.only.split(",")) if getattr(args, "only", None) else None
    try:
        jobs_plan = plan(quick, only)
    except SceneError as e:
        print(f"pancoat study: {e}", file=sys.stderr)
        return EXIT_INPUT
    if not jobs_plan:
        print("pancoat study: no case matches --only; cases: " + ", ".join(c.name for c in CASES), file=sys.stderr)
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
    todo, results = [], {}
    for c, sc, ov in jobs_plan:
        toml = sc.to_toml()
        if getattr(args, "reuse", False) and sweep.run_is_complete(runs / f"{c.name}.h5", toml):
            results[c.name] = "reused"
            continue
        todo.append(sweep.Case(len(todo), c.name, {}, tuple(ov), toml))
    label = "QUICK version" if quick else "full version"
    print(f"pancoat study coating, {label}: {len(jobs_plan)} cases, {len(todo)} to run on {n_jobs} processes",
          file=sys.stderr)
    status = EXIT_OK

    def on_row(case, row):
        nonlocal status
        results[case.name] = row.get("status")
        print(f"  {case.name}: {row.get('status')}, {float(row.get('wall_time', math.nan)):.0f} s wall; elapsed "
              f"{(time.perf_counter() - t_start) / 60:.1f} min", file=sys.stderr)
        if row.get("status") != "done":
            status = EXIT_NUMERICAL

    if todo:
        if sweep.run_cases(todo, runs, {}, on_row=on_row, workers=n_jobs, stream=sys.stderr, label="study"):
            print("pancoat study: interrupted; writing the report from the runs that finished", file=sys.stderr)
            status = EXIT_INTERRUPTED
    wall = time.perf_counter() - t_start
    path = write_report(out, [c for c, *_ in jobs_plan], quick=quick, wall=wall, jobs=n_jobs,
                        overrides={c.name: ov for c, _, ov in jobs_plan})
    print(f"pancoat study: report {path} ({wall / 60:.1f} min wall)", file=sys.stderr)
    return status


# ------------------------------------------------------------------------ report
def _b_err(ca) -> float:
    from pancoat.analyze import _b_err as err
    return err(ca)


def _fmt(v, f=".3g"):
    return "n/a" if v is None or not (isinstance(v, (int, float)) and math.isfinite(v)) else f"{v:{f}}"


def analyse_runs(out: Path, cases) -> dict:
    from pancoat.core.analysis import analyze
    from pancoat.core.coating_analysis import analyze_coating
    res = {}
    for c in cases:
        p = out / "runs" / f"{c.name}.h5"
        if not p.exists():
            continue
        try:
            res[c.name] = (analyze_coating(str(p)), analyze(str(p)))
        except Exception as e:          # the report says which run could not be read, and why
            res[c.name] = e
    return res


def trend_rows(res: dict) -> list[tuple]:
    """(trend, cases compared, our CoV sqrt(t) values, agrees?) for the published trends."""
    def v(name):
        r = res.get(name)
        return r[0].cov_sqrt_t if isinstance(r, tuple) else math.nan
    rows = []
    for trend, names, want in (("falls with pan speed", ("speed_10rpm", "base", "speed_30rpm"), "down"),
                               ("rises with batch load", ("load_190", "base", "load_380"), "up"),
                               ("falls with spray-zone area", ("base", "wide_fans"), "down")):
        vals = [v(n) for n in names]
        ok = all(math.isfinite(x) for x in vals)
        if ok:
            diffs = [b - a for a, b in zip(vals, vals[1:])]
            agree = all(d < 0 for d in diffs) if want == "down" else all(d > 0 for d in diffs)
        else:
            agree = None
        rows.append((trend, names, vals, agree))
    return rows


def write_report(out: Path, cases, *, quick: bool, wall: float, jobs: int, overrides: dict) -> str:
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    res = analyse_runs(out, cases)
    lines = [f"# Coating study: {SCENE}", ""]
    if quick:
        lines += [f"**QUICK version**: {QUICK_SPRAY:g} s of spray instead of 10 s; CoV sqrt(t) and b carry the "
                  "noise of few passes.", ""]
    lines += [f"Run {datetime.date.today().isoformat()} on {platform.machine()} ({os.cpu_count()} cores), "
              f"{jobs} processes, {wall / 60:.1f} min wall. Command: `pancoat study coating"
              f"{' --quick' if quick else ''} -o {out.name}`.", ""]
    lines += ["CoV sqrt(t) against renewal theory, as measured / predicted for each spray-zone definition "
              "(rays; geometric zone), three ways: from the residence and cycle times, sqrt(mu_c (CoV_tau^2 + "
              "CoV_c^2)) (Kalbag & Wassgren 2009); with each pass's own collected mass as its cycle's reward; "
              "and that with the measured correlation of successive cycles.", "",
              "| case | what | angle [deg] | CoV end | CoV sqrt(t) [s^1/2] | b ± se | rays: tau, mass, correlated "
              "| zone: tau, mass, correlated | band/cap per area | spray loss | intra CoV | wall [s] |",
              "|" + "---|" * 12]
    for c in cases:
        r = res.get(c.name)
        if r is None:
            lines.append(f"| {c.name} | {c.what} | not run |" + " |" * 9)
            continue
        if not isinstance(r, tuple):
            lines.append(f"| {c.name} | {c.what} | failed: {type(r).__name__}: {r} |" + " |" * 9)
            continue
        ca, da = r
        ratios = {k: ", ".join(_fmt((ca.passes.get(k) or {}).get(f"ratio_measured_to_{w}"), ".2f")
                               for w in ("renewal", "reward_renewal", "correlated_renewal"))
                  for k in ("rays", "zone")}
        lines.append(f"| {c.name} | {c.what} | {_fmt(da.angle_mean, '.1f')} | {_fmt(ca.cov_final)} | "
                     f"{_fmt(ca.cov_sqrt_t)} | {_fmt(ca.b, '.2f')} ± {_fmt(_b_err(ca), '.2f')} | "
                     f"{ratios['rays']} | {ratios['zone']} | {_fmt(ca.band_cap_ratio, '.2f')} | "
                     f"{_fmt(100 * ca.spray_loss, '.1f')} % | {_fmt(ca.intra_cov_mean, '.2f')} | {_fmt(da.wall_seconds, '.0f')} |")
    lines += ["", "## Beside the published trends", "", "| trend | cases | CoV sqrt(t) | here |", "|---|---|---|---|"]
    for trend, names, vals, agree in trend_rows(res):
        verdict = "n/a" if agree is None else ("same" if agree else "not seen")
        lines.append(f"| CoV sqrt(t) {trend} | {' < '.join(names)} | {', '.join(_fmt(x) for x in vals)} | {verdict} |")
    lines += ["", "References: " + "; ".join(f"{t} ({ref})" for t, ref in REFERENCES) + ".", ""]
    base, conv = res.get("base"), res.get("converged")
    if isinstance(base, tuple) and isinstance(conv, tuple):
        lines += ["## Auto settings converged", "", "| quantity | auto | 4x rays, interval / 4 | change |",
                  "|---|---|---|---|"]
        for key, label in (("cov_final", "CoV at the end"), ("b", "b"), ("band_cap_ratio", "band/cap ratio")):
            a, b = getattr(base[0], key), getattr(conv[0], key)
            ch = (b - a) / a * 100 if a and b is not None and math.isfinite(a) and math.isfinite(b) else math.nan
            lines.append(f"| {label} | {_fmt(a)} | {_fmt(b)} | {_fmt(ch, '+.1f')} % |")
        lines.append("")
    lines += ["Not modelled: drying, spray drying, overwetting, air flow. In this ray model the CoV does not "
              "depend on the spray rate.", ""]
    fig, ax = plt.subplots(figsize=(7, 5))
    for c in cases:
        r = res.get(c.name)
        if isinstance(r, tuple) and len(r[0].time):
            ok = (r[0].time > 0) & np.isfinite(r[0].cov)
            ax.loglog(r[0].time[ok], r[0].cov[ok], label=c.name, lw=1)
    t = np.logspace(-0.5, 1.4, 20)
    ax.loglog(t, 0.5 * t ** -0.5, "k--", lw=0.8, label="t^-1/2")
    ax.set_xlabel("spray time [s]")
    ax.set_ylabel("inter-tablet CoV")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    png = out / "cov_vs_time.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    lines += [f"![CoV against time]({png.name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return str(path)
