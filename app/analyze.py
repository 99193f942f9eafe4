"""``pancoat analyze OUT.h5 [--json] [--plot DIR]``: the drum analysis of a run, printed.

Wiring only; the work is :func:`pancoat.core.analysis.analyze`, the PNGs
:func:`pancoat.plots.drum_plots`.
"""
from __future__ import annotations

import json
import math
import sys

from pancoat.console import EXIT_INPUT, EXIT_OK


def _f(v, fmt, unit="", scale=1.0):
    return "undefined" if v is None or not math.isfinite(v) else f"{v * scale:{fmt}}{unit}"


def summary(a) -> str:
    """The analysis as a few readable lines."""
    lines = [f"{a.source}: {a.n_particles} {a.shape}s, {2 * a.drum_radius * 100:.3g} cm x "
             f"{a.drum_width * 100:.3g} cm drum at {a.speed_rpm:g} rpm"
             + ("" if a.complete else " (run incomplete)")]
    lines.append(f"  regime          Fr = {a.froude:.3g}: {a.regime} (from the Froude number)")
    asked = "not given (count)" if a.fill_fraction_asked is None else f"{a.fill_fraction_asked:.3f}"
    lines.append(f"  fill fraction   asked {asked}, reached {_f(a.fill_fraction_reached, '.3f')} "
                 f"(settled bed's free surface)")
    lines.append(f"  rotation        starts at t = {a.rotation_start:.3g} s"
                 + (f"; {a.settle_reason}; mean particle speed then {_f(a.settled_mean_speed, '.2g', ' mm/s', 1e3)}"
                    if a.settle_reason else ""))
    if a.steady:
        lines.append(f"  steady state    after {a.steady_time:.2f} s of rotation")
    else:
        lines.append("  steady state    not reached")
    lines.append(f"  window          t = {a.window[0]:.3g} .. {a.window[1]:.3g} s (simulated time)")
    lines.append(f"  angle of repose {_f(a.angle_mean, '.1f', ' deg')} +- {_f(a.angle_std, '.1f', ' deg')} "
                 f"(sd over frames)")
    lines.append(f"  surface speed   {_f(a.speed_mean, '.1f', ' mm/s', 1e3)} +- "
                 f"{_f(a.speed_std, '.1f', ' mm/s', 1e3)} (mean along the surface, top layer)")
    lines.append(f"  chord length    {_f(a.chord_length, '.1f', ' cm', 1e2)}")
    lines.append("  profile         x     v [mm/s]   sd")
    for x, m, s in zip(a.x_bins, a.profile_mean, a.profile_std):
        lines.append(f"                  {x:5.3f} {_f(float(m), '8.1f', '', 1e3)} {_f(float(s), '6.1f', '', 1e3)}")
    if a.contact_fractions:
        lines.append("  contacts        " + ", ".join(f"{k} {100 * v:.1f}%" for k, v in a.contact_fractions.items()))
    if a.shape == "tablet" and a.particle_pair_fractions:
        lines.append("  tablet-tablet   " + ", ".join(f"{k.split()[-1]} {100 * v:.1f}%"
                                                      for k, v in a.particle_pair_fractions.items()))
    ok = int(a.frame_ok.sum()) if len(a.frame_ok) else 0
    lines.append(f"  frames          {ok} of {len(a.time)} with a defined surface")
    for r, n in a.frame_reasons.items():
        lines.append(f"                  {n} without: {r}")
    lines.append(f"  criterion       {a.steady_criterion}")
    for w in a.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def main(args) -> int:
    from pancoat.core.analysis import AnalysisError, analyze
    from pancoat.plots import drum_plots
    try:
        a = analyze(args.file, bins=args.bins)
    except AnalysisError as e:
        print(f"pancoat analyze: {e}", file=sys.stderr)
        return EXIT_INPUT
    paths = drum_plots(a, args.plot) if args.plot else []
    if args.json:
        d = a.to_dict()
        d["plots"] = paths
        json.dump(d, sys.stdout, indent=1, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(summary(a))
        for p in paths:
            print(f"plot: {p}")
    return EXIT_OK
