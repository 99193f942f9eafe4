"""The PNGs of a coating analysis (matplotlib, Agg backend) for ``pancoat analyze --plot``:
CoV against time and against weight gain, the coating-mass histogram, the residence- and
cycle-time distributions, and the map of coating over the tablet surface.
pancoat.core.coating_analysis computes; this module only draws its results.
"""
from __future__ import annotations

import math
import os

import numpy as np

#: region columns, as core.coating_analysis.REGIONS
UPPER, LOWER, BAND = 0, 1, 2


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float, np.floating)) and math.isfinite(float(v))


def _fmt(v, spec=".3g", unit="") -> str:
    return f"{float(v):{spec}}{unit}" if _finite(v) else "n/a"


def _title(ca) -> str:
    return (f"{ca.n_particles} {ca.shape}s, {_fmt(ca.spray_duration)} s of spray, "
            f"{len(ca.nozzles)} gun{'s' if len(ca.nozzles) != 1 else ''}")


def coating_plots(ca, out_dir) -> list[str]:
    """Write the PNGs of a :class:`pancoat.core.coating_analysis.CoatingAnalysis` into
    ``out_dir`` and return their paths (those whose data exist)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for draw in (_cov_time, _cov_weight_gain, _mass_histogram, _passes, _surface_map):
        fig = draw(ca, plt)
        if fig is None:
            continue
        p = os.path.join(out_dir, f"coating_{draw.__name__.lstrip('_')}.png")
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def _plain_log_ticks(ax):
    """Tick labels 0.2, 0.5, 1, 2 instead of 2 x 10^-1 on log axes."""
    from matplotlib.ticker import FuncFormatter
    fmt = FuncFormatter(lambda v, _: f"{v:g}")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(fmt)
        axis.set_minor_formatter(FuncFormatter(
            lambda v, _: f"{v:g}" if v > 0 and round(v / 10 ** math.floor(math.log10(v))) in (2, 5) else ""))


def _cov_points(ca):
    t, c = np.asarray(ca.time, float), np.asarray(ca.cov, float)
    ok = (t > 0) & np.isfinite(c) & (c > 0)
    return t, c, ok


def _cov_time(ca, plt):
    """CoV against time since the spray start, log-log, with the fit and t^-1/2."""
    t, c, ok = _cov_points(ca)
    if ok.sum() < 2:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.6))
    ax.loglog(t[ok], c[ok], ".", ms=3, color="C0", label="inter-tablet CoV")
    t0, t1 = ca.fit_window
    if _finite(t0) and _finite(ca.a):
        ax.axvspan(t0, t1, color="0.9", zorder=0, label="fit window")
        tt = np.geomspace(t[ok][0], t[ok][-1], 50)
        err = max(ca.b_err, ca.b_err_tablets) if _finite(ca.b_err_tablets) else ca.b_err
        ax.loglog(tt, ca.a * tt ** -ca.b, "-", color="C3", lw=1.2,
                  label=f"fit a t$^{{-b}}$: b = {ca.b:.3f} ± {_fmt(err, '.3f')}")
    # the t^-1/2 reference through the last point: CoV sqrt(t) = const
    if _finite(ca.cov_sqrt_t):
        tt = np.geomspace(t[ok][0], t[ok][-1], 50)
        ax.loglog(tt, ca.cov_sqrt_t / np.sqrt(tt), "--", color="k", lw=0.9,
                  label=f"t$^{{-1/2}}$ through the end (CoV√t = {ca.cov_sqrt_t:.3g} s$^{{1/2}}$)")
    for key, ls in (("rays", ":"), ("zone", "-.")):
        pred = (ca.passes.get(key) or {}).get("renewal_cov_sqrt_t")
        if _finite(pred):
            tt = np.geomspace(max(t[ok][0], t[ok][-1] / 30), t[ok][-1], 20)
            ax.loglog(tt, pred / np.sqrt(tt), ls, color="C2" if key == "rays" else "C4", lw=1.0,
                      label=f"renewal theory, {key} passes ({pred:.3g} s$^{{1/2}}$)")
    _plain_log_ticks(ax)
    ax.set_xlabel("time since the spray start t [s]")
    ax.set_ylabel("CoV of coating mass between tablets")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper right")
    ax.set_title(_title(ca), fontsize=9)
    fig.tight_layout()
    return fig


def _cov_weight_gain(ca, plt):
    """CoV against % weight gain (log-log), with the extrapolation to the target gain."""
    t, c, ok = _cov_points(ca)
    wg = np.asarray(ca.weight_gain_pct, float)
    ok &= np.isfinite(wg) & (wg > 0)
    if ok.sum() < 2:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.6))
    ax.loglog(wg[ok], c[ok], ".", ms=3, color="C0", label="inter-tablet CoV")
    if _finite(ca.cov_at_target) or _finite(ca.cov_at_target_sqrt):
        w_end, c_end = wg[ok][-1], c[ok][-1]
        w_t = ca.target_weight_gain
        ww = np.geomspace(min(w_end, w_t), max(w_end, w_t), 30)
        if _finite(ca.cov_at_target_sqrt):
            ax.loglog(ww, c_end * np.sqrt(w_end / ww), "--", color="k", lw=0.9, label="t$^{-1/2}$ from the end")
            ax.loglog([w_t], [ca.cov_at_target_sqrt], "s", color="k", ms=6, mfc="none",
                      label=f"{w_t:g} % gain: CoV {ca.cov_at_target_sqrt:.3g} (t$^{{-1/2}}$)")
        if _finite(ca.cov_at_target):
            ax.loglog([w_t], [ca.cov_at_target], "o", color="C3", ms=6, mfc="none",
                      label=f"{w_t:g} % gain: CoV {ca.cov_at_target:.3g} (fit, b = {ca.b:.3f})")
    _plain_log_ticks(ax)
    ax.set_xlabel("mean weight gain [%]")
    ax.set_ylabel("CoV of coating mass between tablets")
    if _finite(ca.target_time):
        ax.text(0.02, 0.03, f"{ca.target_weight_gain:g} % gain after {ca.target_time:.3g} s of spray\n"
                f"(mean film {_fmt(ca.film_thickness_final_um)} µm now)",
                transform=ax.transAxes, ha="left", va="bottom", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper right")
    ax.set_title(_title(ca), fontsize=9)
    fig.tight_layout()
    return fig


def _mass_histogram(ca, plt):
    """Histogram of coating mass per tablet at the end of the spray [mg]."""
    h = ca.mass_hist or {}
    edges, counts = np.asarray(h.get("edges", []), float), np.asarray(h.get("counts", []), float)
    if counts.size == 0 or counts.sum() == 0 or not (_finite(ca.mass_final_mean) and ca.mass_final_mean > 0):
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.4))
    e = 1e6 * edges
    ax.bar(e[:-1], counts, width=np.diff(e), align="edge", color="C0", alpha=0.75, edgecolor="white", lw=0.5)
    if _finite(ca.mass_final_mean):
        m = 1e6 * ca.mass_final_mean
        ax.axvline(m, color="C3", lw=1.2, label=f"mean {m:.3g} mg ({_fmt(ca.weight_gain_final)} % gain)")
        if _finite(ca.cov_final):
            for s in (-1, 1):
                ax.axvline(m * (1 + s * ca.cov_final), color="C3", lw=0.8, ls="--",
                           label=f"± 1 sd (CoV {ca.cov_final:.3f})" if s > 0 else None)
    ax.set_xlabel("coating mass per tablet [mg of solids]")
    ax.set_ylabel("tablets")
    ax.legend(fontsize=8)
    ax.set_title(f"{_title(ca)}: coating at the end", fontsize=9)
    fig.tight_layout()
    return fig


def _passes(ca, plt):
    """Residence time per pass, cycle time and passes per tablet, ray and zone passes."""
    keys = [k for k in ("rays", "zone") if ca.passes.get(k)]
    if not keys:
        return None
    fig, axes = plt.subplots(len(keys), 3, figsize=(11, 3.3 * len(keys)), squeeze=False)
    labels = {"rays": "ray hits", "zone": "geometric zone"}
    for row, key in zip(axes, keys):
        st = ca.passes[key]
        for ax, (what, scale, unit, color) in zip(row, (("residence", 1e3, "ms", "C0"), ("cycle", 1.0, "s", "C1"),
                                                        ("passes_per_tablet", 1.0, "", "C2"))):
            d = st[what]
            edges, counts = np.asarray(d["hist"]["edges"], float), np.asarray(d["hist"]["counts"], float)
            if counts.size and counts.sum() > 0:
                dens = counts / (counts.sum() * np.diff(edges * scale))
                ax.bar(edges[:-1] * scale, dens, width=np.diff(edges * scale), align="edge", color=color,
                       alpha=0.75, edgecolor="white", lw=0.4)
                if _finite(d["mean"]):
                    ax.axvline(d["mean"] * scale, color="k", lw=1)
            else:
                ax.text(0.5, 0.5, "none", transform=ax.transAxes, ha="center", va="center", color="0.5")
            name = {"residence": "residence time per pass", "cycle": "cycle time between passes",
                    "passes_per_tablet": "passes per tablet"}[what]
            ax.set_xlabel(f"{name}" + (f" [{unit}]" if unit else ""))
            ax.set_title(f"{labels[key]}: mean {_fmt(d['mean'] * scale)}{(' ' + unit) if unit else ''}, "
                         f"CoV {_fmt(d['cov'], '.2f')} (n = {d['n']})", fontsize=8.5)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("probability density [1/ms]")
        row[1].set_ylabel("probability density [1/s]")
        row[2].set_ylabel("share of tablets")
        ren, ratio = st.get("renewal_cov_sqrt_t"), st.get("ratio_measured_to_renewal")
        row[1].text(0.97, 0.95, f"renewal CoV√t = {_fmt(ren)} s$^{{1/2}}$\nmeasured / renewal = {_fmt(ratio, '.2f')}",
                    transform=row[1].transAxes, ha="right", va="top", fontsize=8,
                    bbox=dict(fc="white", ec="0.7", alpha=0.9))
    fig.suptitle(f"{_title(ca)}: spray-zone passes", fontsize=9.5)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ the surface map
def _azimuth_column(lo, hi):
    """The column of the bin bounds that is the azimuth: it spans one turn (2 pi rad or
    360 deg); None when neither does."""
    best, best_err = None, 0.02
    for k in (1, 0):
        span = float(hi[:, k].max() - lo[:, k].min())
        for turn in (2 * math.pi, 360.0):
            err = abs(span - turn) / turn
            if err < best_err:
                best, best_err = (k, turn), err
    return best


def _surface_map(ca, plt):
    """Bed-mean coating per area over the body-frame bins, relative to the surface mean:
    the upper cap (or hemisphere) as a disc seen from above, the band as a strip around
    the rim, the lower cap as a disc seen from below."""
    lay = ca.map_layout or {}
    rel = np.asarray(ca.map_relative, float)
    if rel.size == 0 or not np.isfinite(rel).any() or "feature" not in lay:
        return None
    from matplotlib.collections import PatchCollection
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.patches import Rectangle, Wedge

    feat = np.asarray(lay["feature"]).astype(int)
    lo, hi = np.asarray(lay.get("lo", []), float), np.asarray(lay.get("hi", []), float)
    az = _azimuth_column(lo, hi) if lo.ndim == 2 and lo.shape == (rel.size, 2) else None
    span = max(float(np.nanmax(np.abs(rel - 1.0))), 0.05)
    norm = TwoSlopeNorm(vmin=1.0 - span, vcenter=1.0, vmax=1.0 + span)
    cmap = "RdBu_r"
    ratio = ca.band_cap_ratio
    title = (f"coating per area / surface mean (bed average over {ca.n_particles} tablets)\n"
             f"band/cap ratio per area {_fmt(ratio, '.3f') if ratio is not None else 'n/a (no band)'}, "
             f"intra-tablet CoV {_fmt(ca.intra_cov_mean, '.3f')}")
    if az is None:
        # no recognisable azimuth: one bar per bin, grouped by region
        fig, ax = plt.subplots(figsize=(8, 3.8))
        order = np.argsort(feat, kind="stable")
        ax.bar(np.arange(rel.size), rel[order], color=[f"C{f}" for f in feat[order]])
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel("map bin (grouped: upper cap, lower cap, band)")
        ax.set_ylabel("coating per area / mean")
        ax.set_title(title, fontsize=9)
        fig.tight_layout()
        return fig
    ka, turn = az
    kr = 1 - ka
    to_deg = 360.0 / turn
    present = [f for f in (UPPER, LOWER, BAND) if (feat == f).any()]
    # a bin's row bounds may run either way (a cap's z falls from its apex)
    row_lo = {f: float(min(lo[feat == f, kr].min(), hi[feat == f, kr].min())) for f in present}
    row_hi = {f: float(max(lo[feat == f, kr].max(), hi[feat == f, kr].max())) for f in present}
    centre = {f: 0.5 * (row_lo[f] + row_hi[f]) for f in present}

    def pole_of(f):
        """The end of region f's row range away from the others (the cap's apex)."""
        a, b = row_lo[f], row_hi[f]
        others = [centre[g] for g in present if g != f]
        if not others:
            return a, b - a
        ref = centre[BAND] if BAND in centre else others[0]
        return (a if abs(a - ref) > abs(b - ref) else b), b - a

    discs = [f for f in (UPPER, LOWER) if f in present]
    ncols = len(discs) + (1 if BAND in present else 0)
    widths = [1.0] * len(discs) + ([1.8] if BAND in present else [])
    fig, axes = plt.subplots(1, ncols, figsize=(3.2 * sum(widths) + 1.2, 4.1), layout="constrained",
                             gridspec_kw=dict(width_ratios=widths), squeeze=False)
    axes = list(axes[0])
    names = {UPPER: "upper cap, seen from +z", LOWER: "lower cap, seen from -z", BAND: "band, unrolled"}
    if ca.shape == "capsule":
        names = {UPPER: "upper hemisphere, from +z", LOWER: "lower hemisphere, from -z", BAND: "cylinder, unrolled"}
    elif ca.shape == "sphere" or present == [UPPER]:
        names = {UPPER: "whole surface: the first bin row at the centre, the last at the rim"}
    coll = None
    panel = 0
    for f in discs:
        ax = axes[panel]
        panel += 1
        pole, length = pole_of(f)
        patches, values = [], []
        for b in np.nonzero(feat == f)[0]:
            r0 = abs(lo[b, kr] - pole) / length
            r1 = abs(hi[b, kr] - pole) / length
            r0, r1 = min(r0, r1), max(r0, r1)
            p0, p1 = lo[b, ka] * to_deg, hi[b, ka] * to_deg
            if f == LOWER:                    # seen from below, the azimuth runs the other way
                p0, p1 = -p1, -p0
            patches.append(Wedge((0, 0), r1, p0, p1, width=r1 - r0))
            values.append(rel[b])
        coll = PatchCollection(patches, cmap=cmap, norm=norm, edgecolor="0.3", lw=0.4)
        coll.set_array(np.asarray(values))
        ax.add_collection(coll)
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_title(names[f], fontsize=8.5)
    if BAND in present:
        ax = axes[panel]
        sel = np.nonzero(feat == BAND)[0]
        up = centre.get(UPPER)
        # the upper cap's side at the top of the strip
        flip = up is not None and up < centre[BAND]
        patches, values = [], []
        for b in sel:
            y0, y1 = lo[b, kr], hi[b, kr]
            if flip:
                y0, y1 = -y1, -y0
            patches.append(Rectangle((lo[b, ka] * to_deg, y0), (hi[b, ka] - lo[b, ka]) * to_deg, y1 - y0))
            values.append(rel[b])
        coll = PatchCollection(patches, cmap=cmap, norm=norm, edgecolor="0.3", lw=0.4)
        coll.set_array(np.asarray(values))
        ax.add_collection(coll)
        ys = np.concatenate([lo[sel, kr], hi[sel, kr]]) * (-1 if flip else 1)
        ax.set_xlim(lo[sel, ka].min() * to_deg, hi[sel, ka].max() * to_deg)
        ax.set_ylim(ys.min(), ys.max())
        from matplotlib.ticker import MultipleLocator
        ax.xaxis.set_major_locator(MultipleLocator(90))
        ax.set_xlabel("azimuth [deg]")
        ax.set_yticks([ys.min(), ys.max()], ["lower rim", "upper rim"] if up is not None else ["", ""], fontsize=7.5)
        ax.set_title(names[BAND], fontsize=8.5)
    fig.colorbar(coll, ax=axes, fraction=0.04, pad=0.03, label="coating per area / surface mean")
    fig.suptitle(title, fontsize=9)
    if lay.get("sectors"):
        fig.supxlabel(f"{rel.size} equal-area bins in the body frame ({lay['sectors']} sectors, {lay.get('rows', '?')} rows; "
                      f"the cap ring next to each rim is a row of its own)", fontsize=7.5, color="0.35")
    return fig
