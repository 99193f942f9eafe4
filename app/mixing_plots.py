"""The PNG of a mixing analysis (matplotlib, Agg backend) for ``pancoat analyze --plot``:
the Lacey index against time for each colouring, and the axial mean-square displacement
with the dispersion fit.  pancoat.core.mixing computes; this module only draws.
"""
from __future__ import annotations

import math
import os

import numpy as np

#: legend names of the colourings
LABELS = {"axial": "axial halves (y)", "side": "sides (x)", "radial": "inner / outer (r)"}


def mixing_plot(mix, out_dir) -> str:
    """Write ``mixing.png`` of a :class:`pancoat.core.mixing.MixingAnalysis` into
    ``out_dir`` and return its path."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    for i, (k, c) in enumerate(mix.colourings.items()):
        colour = f"C{i}"
        t90 = f"t90 = {c.t90:.3g} s" if math.isfinite(c.t90) else "t90 not reached"
        style = dict(marker=".", ms=3) if len(c.time) <= 100 else {}
        ax1.plot(c.time, c.lacey, "-", lw=0.9, color=colour, label=f"{LABELS.get(k, k)}: {t90}", **style)
        if math.isfinite(c.t90):
            ax1.plot([c.t90], [mix.mixed_level], "o", mfc="none", ms=8, mew=1.5, color=colour)
    ax1.axhline(mix.mixed_level, color="0.3", lw=0.8, ls="--", label=f"M = {mix.mixed_level:g} (t90 circled)")
    ax1.axhline(0.0, color="0.6", lw=0.6)
    ax1.set_ylim(min(-0.05, _lowest(mix) - 0.05), 1.1)
    ax1.set_xlabel("time since the drum started turning [s]")
    ax1.set_ylabel("Lacey mixing index M")
    ax1.set_title(f"bed coloured in halves at t = {mix.colouring_time:.3g} s; "
                  f"cells {mix.cell_size * 1e3:.3g} mm (>= {mix.min_cell_count} particles)", fontsize=9)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8, loc="best")

    a = mix.axial_dispersion
    tau, msd = np.asarray(a.tau, float), 1e6 * np.asarray(a.msd, float)
    ok = (tau > 0) & (msd > 0)
    if ok.any():
        ax2.loglog(tau[ok], msd[ok], ".", ms=4, color="0.55", label="all particles")
        inner = 1e6 * np.asarray(a.msd_interior, float)
        good = ok & np.isfinite(inner) & (inner > 0)
        if good.any():
            ax2.loglog(tau[good], inner[good], "o", ms=4, mfc="none", color="C0",
                       label=f"starting >= {a.margin * 1e3:.2g} mm from the bed's ends (fitted)")
        if math.isfinite(a.saturation) and a.saturation > 0:
            ax2.axhline(1e6 * a.saturation, color="0.3", lw=0.8, ls="--", label="saturation 2 var(y)")
        if math.isfinite(a.D):
            t0, t1 = a.fit_range
            ax2.axvspan(t0, t1, color="0.93", zorder=0, label="fit range")
            tt = np.geomspace(t0, t1, 60)
            line = 1e6 * (2.0 * a.D * tt + a.intercept)
            ax2.loglog(tt[line > 0], line[line > 0], "-", color="C3", lw=1.5,
                       label=f"2 D tau + b: D = {a.D * 1e6:.3g} ± {a.D_err * 1e6:.2g} mm²/s")
        ax2.set_ylim(0.5 * float(msd[ok].min()), 2.0 * max(float(msd[ok].max()), 1e6 * a.saturation))
        ax2.legend(fontsize=7, loc="best", framealpha=0.9)
        _plain_log_ticks(ax2)
    else:
        ax2.text(0.5, 0.5, "no axial MSD\n" + a.reason, ha="center", va="center", wrap=True,
                 transform=ax2.transAxes, fontsize=8)
    ax2.set_xlabel("lag tau [s]")
    ax2.set_ylabel("axial mean-square displacement [mm²]")
    ax2.set_title("axial dispersion: MSD = <(y(t + tau) - y(t))²>" if math.isfinite(a.D)
                  else "axial dispersion: undefined", fontsize=9)
    ax2.grid(alpha=0.3, which="both")
    fig.tight_layout()
    p = os.path.join(out_dir, "mixing.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _plain_log_ticks(ax):
    """Tick labels 0.02, 0.05, 0.1 instead of 2 x 10^-2 on log axes."""
    from matplotlib.ticker import FuncFormatter, LogLocator
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        axis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}"))


def _lowest(mix) -> float:
    vals = [float(np.nanmin(c.lacey)) for c in mix.colourings.values() if np.isfinite(c.lacey).any()]
    return min(vals) if vals else 0.0
