"""The PNG of an impact-energy spectrum (matplotlib, Agg backend) for ``pancoat analyze
--plot``: impacts per particle per second in each quarter-decade energy bin, one step
line per contact kind.  pancoat.core.impacts computes; this module only draws.
"""
from __future__ import annotations

import os

import numpy as np


def impact_plot(imp, out_dir) -> str:
    """Write ``impacts.png`` of a :class:`pancoat.core.impacts.ImpactAnalysis` into
    ``out_dir`` and return its path."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    edges = np.asarray(imp.edges)
    seconds = max(imp.window[1] - imp.window[0], 1e-300)
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    used = [k for k in imp.kinds if k.impacts]
    lo, hi = len(edges) - 1, 0
    for i, k in enumerate(used):
        c = np.asarray(k.counts, float)
        nz = np.flatnonzero(c)
        lo, hi = min(lo, nz[0]), max(hi, nz[-1])
        rate = c / (seconds * max(imp.particles, 1))
        ax.stairs(rate, edges, color=f"C{i}", lw=1.4,
                  label=f"{k.kind}: {k.impacts} impacts, median {k.median_energy:.1e} J")
        ax.axvline(k.median_energy, color=f"C{i}", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_yscale("log")
    if used:
        ax.set_xlim(edges[max(lo - 1, 0)], edges[min(hi + 2, len(edges) - 1)])
    ax.set_xlabel("impact energy m* v_n^2 / 2 at the first touch [J]")
    ax.set_ylabel("impacts per particle per second, per bin")
    ax.set_title(f"impact-energy spectrum, t = {imp.window[0]:.3g} .. {imp.window[1]:.3g} s "
                 f"({imp.particles} particles; bins of 1/4 decade; medians dotted)", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = os.path.join(out_dir, "impacts.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
