"""The impact-energy spectrum of a run: what attrition and chipping follow, per contact kind.

The engine counts every contact's start by its kind (particle-particle, the analytic
walls, each mesh wall: a baffle set, a CAD pan) and by its impact energy
E = m* v_n^2 / 2 at the first touch, m* the reduced mass (the body's mass against a
wall), in bins of a quarter decade (core/_engine.pyx ``Engine.impacts``).  The run file
holds the counts so far at every frame (``/contacts/impacts``, F x kinds x bins), so
the spectrum of any window is the difference of two frames.  Here: the window of the
drum analysis (its steady part) or the whole run after the drum starts.

Multi-sphere tablets record none (one body's touch starts several member contacts).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .analysis import json_clean, with_run_file


class ImpactAnalysisError(ValueError):
    """The file holds no impact counts (a run written before they were recorded)."""


@dataclass(frozen=True)
class ImpactKind:
    """One contact kind's spectrum over the window."""

    kind: str
    impacts: int                  # contact starts in the window
    rate_per_particle: float      # impacts per particle per second
    mean_energy: float            # J (from the bins' geometric centres)
    median_energy: float          # J (interpolated in log E)
    p90_energy: float             # J: 90 % of the impacts are below
    counts: tuple                 # per bin


@dataclass(frozen=True)
class ImpactAnalysis:
    source: str
    window: tuple                 # (t0, t1) [s]
    particles: int
    edges: tuple                  # bin edges [J]
    kinds: tuple                  # of ImpactKind
    warnings: tuple = field(default=())

    def to_dict(self) -> dict:
        return json_clean({
            "window": list(self.window), "particles": self.particles, "edges": list(self.edges),
            "energy": "m* v_n^2 / 2 at the first touch [J]",
            "kinds": {k.kind: {"impacts": k.impacts, "rate_per_particle": k.rate_per_particle,
                               "mean_energy": k.mean_energy, "median_energy": k.median_energy,
                               "p90_energy": k.p90_energy, "counts": list(k.counts)} for k in self.kinds},
            "warnings": list(self.warnings)})


def _quantile(counts: np.ndarray, edges: np.ndarray, q: float) -> float:
    """The q-quantile of a binned distribution, linear in log E within its bin."""
    total = counts.sum()
    if total == 0:
        return math.nan
    c = np.cumsum(counts) / total
    k = int(np.searchsorted(c, q))
    lo = c[k - 1] if k > 0 else 0.0
    f = (q - lo) / (c[k] - lo) if c[k] > lo else 0.5
    le = np.log10(edges)
    return float(10 ** (le[k] + f * (le[k + 1] - le[k])))


def spectrum(counts: np.ndarray, edges: np.ndarray, kind: str, seconds: float, particles: int) -> ImpactKind:
    counts = np.asarray(counts, dtype=np.int64)
    n = int(counts.sum())
    centres = np.sqrt(edges[:-1] * edges[1:])
    mean = float((counts * centres).sum() / n) if n else math.nan
    rate = n / (seconds * particles) if seconds > 0 and particles > 0 else math.nan
    return ImpactKind(kind, n, rate, mean, _quantile(counts, edges, 0.5), _quantile(counts, edges, 0.9),
                      tuple(int(x) for x in counts))


def analyze_impacts(path_or_file, window=None) -> ImpactAnalysis:
    """The spectrum of each contact kind over ``window`` (t0, t1) [s]; default: from
    the drum's start of rotation (or the first frame) to the last frame."""
    return with_run_file(path_or_file, lambda f: _analyze(f, window))


def _analyze(f, window) -> ImpactAnalysis:
    c = f.get("contacts")
    if c is None or "impacts" not in c:
        raise ImpactAnalysisError(f"{f.filename}: no /contacts/impacts (written by a pancoat without the "
                                  "impact spectrum)")
    ds = c["impacts"]
    t = np.asarray(f["frames/time"][:], float)
    if len(t) < 2 or ds.shape[0] < 2:
        raise ImpactAnalysisError(f"{f.filename}: fewer than two frames: no window to count impacts in")
    edges = np.asarray(ds.attrs["edges"], float)
    kinds = [k.decode() if isinstance(k, bytes) else str(k) for k in ds.attrs["kinds"]]
    warnings = []
    if window is None:
        t0 = float(f.attrs.get("rotation_start", t[0]))
        window = (max(t0, float(t[0])), float(t[-1]))
    i0 = int(np.searchsorted(t, window[0] - 1e-12))
    i1 = int(np.searchsorted(t, window[1] + 1e-12)) - 1
    i0 = min(max(i0, 0), len(t) - 2)
    i1 = max(min(i1, len(t) - 1), i0 + 1)
    seconds = float(t[i1] - t[i0])
    n = int(f["particles/mass"].shape[0])
    diff = np.asarray(ds[i1], np.int64) - np.asarray(ds[i0], np.int64)
    out = tuple(spectrum(diff[k], edges, kinds[k], seconds, n) for k in range(len(kinds)))
    if str(f["particles"].attrs.get("shape", "")) == "multisphere":
        warnings.append("multi-sphere tablets record no impacts (one body's touch starts several member contacts)")
    for k in out:
        if 0 < k.impacts < 100:
            warnings.append(f"{k.kind}: only {k.impacts} impacts in the window: its quantiles are rough")
        lo, hi = k.counts[0], k.counts[-1]
        if k.impacts and (lo + hi) > 0.01 * k.impacts:
            warnings.append(f"{k.kind}: {100 * (lo + hi) / k.impacts:.1f} % of the impacts fall in the end bins "
                            f"(below {edges[1]:.0e} J or above {edges[-2]:.0e} J)")
    return ImpactAnalysis(str(f.filename), (float(t[i0]), float(t[i1])), n, tuple(edges), out, tuple(warnings))


def summary(a: ImpactAnalysis) -> str:
    lines = [f"impacts: contact starts by kind over t = {a.window[0]:.3g} .. {a.window[1]:.3g} s, energy "
             "m* v_n^2/2 at the first touch"]
    for k in a.kinds:
        if k.impacts == 0:
            lines.append(f"  {k.kind:<26} none")
            continue
        lines.append(f"  {k.kind:<26} {k.impacts:>9d} ({k.rate_per_particle:.3g} per particle per s); energy "
                     f"median {k.median_energy:.2e} J, 90 % below {k.p90_energy:.2e} J, mean {k.mean_energy:.2e} J")
    for w in a.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)
