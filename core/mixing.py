"""Mixing analysis of a drum run: the Lacey index of a bed coloured in two halves, the
time to 90 % mixed, and the axial dispersion coefficient (docs/physics.md §6, *Mixing*).

numpy + h5py only; the PNG of ``pancoat analyze --plot`` is
:func:`pancoat.mixing_plots.mixing_plot`.  Coordinates as in core/analysis.py: the drum
axis is y (end walls at y = +-W/2), the cross-section is x-z, gravity along -z.

Definitions
-----------
Colouring
    At the first frame at or after the start of rotation (the settled fill, before the
    drum turns; :data:`COLOURING_RULE`) every moving particle is given colour 1 or 0 by a
    median split of its centre: *axial* y >= median y (the two halves along the axis),
    *side* x >= median x (right and left of the vertical midplane through the bed), and
    *radial* distance from the drum axis >= its median (outer and inner).  The colours
    are then followed to the end of the run.
Sample cells
    Cubes of side ``cell_size`` fixed in the lab frame (default :data:`DEFAULT_CELL_DIAMETERS`
    bounding diameters).  For the axial and side colourings a face of the grid lies on
    the split plane, so that every cell of the coloured bed holds one colour; the other
    faces lie on the drum axis (x = z = 0) and its mid-plane (y = 0).  The radial split is
    a cylinder no cubic grid follows, so its index does not start at 0.  A cell counts
    when it holds at least :data:`MIN_CELL_COUNT` particles (sparse cells of saltating
    particles are left out).
Lacey index (:func:`lacey`)
    ``M = (s0^2 - s^2) / (s0^2 - sr^2)`` with p the share of colour 1 among the particles
    of the counted cells, ``s0^2 = p (1 - p)`` (segregated), ``sr^2 = p (1 - p) / n``
    (random; n = mean particles per counted cell) and ``s^2 = sum_k n_k (x_k - p)^2 /
    sum_k n_k`` the count-weighted variance of the cells' colour shares x_k.  0 for the
    coloured bed at rest, 1 (in expectation) for a random one, whose sampling scatter is
    about ``sqrt(2 / K) / (n - 1)`` over K cells (:func:`random_lacey_sd`).
Time to mixed
    The first time M >= :data:`MIXED_LEVEL`, interpolated linearly between the frames
    around the crossing (:func:`time_to_mixed`); nan when never reached.
Axial dispersion (:func:`axial_dispersion`)
    ``MSD(tau) = <(y(t + tau) - y(t))^2>`` over particles and start times t from the
    steady state on (else the start of rotation), ``MSD = 2 D tau``.  The end walls cap
    the MSD at 2 var(y) (W^2 / 6 for a bed spread evenly over a width W), and already
    bend it well before: a straight line through the all-particle MSD where it is below
    10 % of that limit still reads D about 15 % low.  So D is the slope of the MSD of the
    particles that *start* at least :data:`INTERIOR_SIGMAS` rms displacements (at the
    fit's longest lag) from the bed's axial ends, which the walls have not reached yet;
    :data:`FIT_RULE` gives the range.  Its uncertainty is the larger of the line's
    standard error and the scatter of D over :data:`MSD_BLOCKS` blocks of start times.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field

import numpy as np

#: default side of the sample cells, in bounding diameters of the particle
DEFAULT_CELL_DIAMETERS = 3.0
#: a sample cell counts when it holds at least this many particles
MIN_CELL_COUNT = 3
#: "mixed" is a Lacey index of at least this
MIXED_LEVEL = 0.9
#: fewer moving particles than this give a warning (the index is mostly sampling noise)
MIN_PARTICLES = 50
#: the colourings, in the order they are reported
COLOURINGS = ("axial", "side", "radial")
COLOURING_RULE = "coloured at the first frame at or after the start of rotation"

#: the dispersion fit: up to where the all-particle MSD reaches this share of 2 var(y) ...
FIT_SATURATION_SHARE = 0.1
#: ... from the first lag whose local log-log slope of the MSD is at most this (past the ballistic start)
BALLISTIC_SLOPE = 1.5
#: fitted: the particles that start at least this many rms displacements from the bed's ends
INTERIOR_SIGMAS = 2.5
#: ... and at least this share of all the (particle, start) pairs must be left
MIN_INTERIOR_SHARE = 0.05
#: blocks of start times for D's scatter
MSD_BLOCKS = 5
#: at least this many lags in the fit, and frames from its start
MIN_FIT_LAGS = 3
MIN_MSD_FRAMES = 8
#: a fitted MSD growing as tau^a with |a - 1| beyond this is not diffusive (a warning)
LINEAR_SLOPE_TOL = 0.15
#: the MSD follows at most this many particles (evenly spaced indices), to bound the memory
MSD_MAX_PARTICLES = 4000
FIT_RULE = (f"a straight line (slope 2 D, free intercept) through the MSD of the particles starting at least "
            f"{INTERIOR_SIGMAS:g} rms displacements from the bed's axial ends, over the lags from the first "
            f"whose local log-log slope is <= {BALLISTIC_SLOPE:g} (past the ballistic start) to the last where "
            f"the all-particle MSD is below {FIT_SATURATION_SHARE:.0%} of its saturation 2 var(y); "
            f"D_err = the larger of the line's standard error and the scatter over {MSD_BLOCKS} blocks of "
            f"start times")


class MixingAnalysisError(ValueError):
    """The file cannot be analysed for mixing (no drum, no frames, no positions, unreadable)."""


# ------------------------------------------------------------------- on arrays
@dataclass(frozen=True)
class LaceySample:
    """The Lacey index of one frame (:func:`lacey`); ``index`` is nan when undefined."""

    index: float
    share: float          # p: share of colour 1 in the counted cells
    mean_count: float     # n: mean particles per counted cell
    cells: int            # K: counted cells
    particles: int        # particles in the counted cells


def lacey(n_k, c_k, min_count: int = MIN_CELL_COUNT) -> LaceySample:
    """The Lacey index of cells holding ``n_k`` particles of which ``c_k`` have colour 1.

    ``M = (s0^2 - s^2) / (s0^2 - sr^2)``, ``s0^2 = p (1 - p)``, ``sr^2 = s0^2 / n``,
    ``s^2 = sum n_k (c_k / n_k - p)^2 / sum n_k`` over the cells with n_k >= min_count
    (module docstring).  nan when no cell counts, or all their particles share a colour.
    """
    n_k = np.asarray(n_k, float)
    c_k = np.asarray(c_k, float)
    keep = n_k >= max(1, min_count)
    n, c = n_k[keep], c_k[keep]
    total, cells = float(n.sum()), int(keep.sum())
    if cells == 0 or total <= 0:
        return LaceySample(math.nan, math.nan, math.nan, 0, 0)
    p = float(c.sum()) / total
    mean_count = total / cells
    s0 = p * (1.0 - p)
    sr = s0 / mean_count
    s2 = float(np.sum(n * (c / n - p) ** 2)) / total
    index = (s0 - s2) / (s0 - sr) if s0 > 0 and s0 > sr else math.nan
    return LaceySample(float(index), p, mean_count, cells, int(round(total)))


def random_lacey_sd(cells: int, mean_count: float) -> float:
    """The sampling scatter of the Lacey index of a random bed, ``sqrt(2 / K) / (n - 1)``
    over K cells of n particles (s^2 is then p (1 - p) chi^2_K / N)."""
    if not (cells > 0 and mean_count > 1):
        return math.nan
    return math.sqrt(2.0 / cells) / (mean_count - 1.0)


def cell_of(position, cell_size: float, origin) -> np.ndarray:
    """The sample cell of each centre: one integer per distinct cube of side ``cell_size``
    [m] of the grid with a corner at ``origin`` (labels 0..K-1, for np.bincount)."""
    idx = np.floor((np.asarray(position, float) - np.asarray(origin, float)) / float(cell_size)).astype(np.int64)
    if idx.size == 0:
        return np.zeros(0, np.intp)
    lo = idx.min(axis=0)
    span = idx.max(axis=0) - lo + 1
    if float(np.prod(span.astype(float))) < 2.0 ** 62:
        key = np.ravel_multi_index((idx - lo).T, span)
        return np.unique(key, return_inverse=True)[1].ravel()
    return np.unique(idx, axis=0, return_inverse=True)[1].ravel()


def lacey_frame(position, colour, cell_size: float, origin, min_count: int = MIN_CELL_COUNT) -> LaceySample:
    """The Lacey index of one frame: centres ``position (N, 3)`` [m], ``colour (N,)`` 0/1,
    cubic cells of side ``cell_size`` [m] with a corner at ``origin``."""
    pos = np.asarray(position, float)
    col = np.asarray(colour, float)
    ok = np.isfinite(pos).all(axis=1)
    cells = cell_of(pos[ok], cell_size, origin)
    return lacey(np.bincount(cells), np.bincount(cells, weights=col[ok]), min_count)


def colour_halves(position, kind: str):
    """The median split of one frame's centres ``position (N, 3)`` [m]: ``(colour, split,
    origin, rule)`` with colour (N,) bool, the median [m] and the grid corner whose faces
    lie on the split plane (the drum axis for the radial split)."""
    pos = np.asarray(position, float)
    if kind == "axial":
        v, what = pos[:, 1], "y"
    elif kind == "side":
        v, what = pos[:, 0], "x"
    elif kind == "radial":
        v, what = np.hypot(pos[:, 0], pos[:, 2]), "distance from the drum axis"
    else:
        raise ValueError(f"colouring {kind!r}: must be one of {', '.join(COLOURINGS)}")
    split = float(np.median(v))
    colour = v >= split
    origin = np.zeros(3)
    if kind == "axial":
        origin[1] = split
    elif kind == "side":
        origin[0] = split
    rule = (f"{what} >= its median {split * 1e3:.4g} mm (colour 1) or below it" +
            ("; the cells' faces lie on the split plane" if kind != "radial" else
             "; cubic cells do not follow the split's cylinder, so M starts above 0"))
    return colour, split, origin, rule


def time_to_mixed(time, index, level: float = MIXED_LEVEL) -> float:
    """The first time ``index >= level``, interpolated linearly from the frame before the
    crossing (its own time when that frame is undefined or the series starts mixed);
    nan when never reached.  ``time``, ``index`` (F,), time ascending [s]."""
    t = np.asarray(time, float)
    m = np.asarray(index, float)
    hit = np.nonzero(np.isfinite(m) & (m >= level))[0]
    if hit.size == 0:
        return math.nan
    i = int(hit[0])
    if i == 0 or not math.isfinite(m[i - 1]) or m[i] == m[i - 1]:
        return float(t[i])
    return float(t[i - 1] + (level - m[i - 1]) / (m[i] - m[i - 1]) * (t[i] - t[i - 1]))


# ------------------------------------------------------------------- axial MSD
def _lags(frames: int) -> np.ndarray:
    """Lags [frames] of the MSD: every lag up to 40, then about 40 more spaced
    geometrically, up to 2/3 of the frames (a third of them stay start times)."""
    top = max(1, (2 * (frames - 1)) // 3)
    lags = np.unique(np.concatenate([np.arange(1, min(top, 40) + 1),
                                     np.round(np.geomspace(1, top, 40)).astype(int)]))
    return lags[(lags >= 1) & (lags <= top)]


def _line(tau, msd):
    """Least squares msd = s tau + b: (s, b, standard error of s); the error is nan with
    two points."""
    x, y = np.asarray(tau, float), np.asarray(msd, float)
    xm, ym = x.mean(), y.mean()
    sxx = float(np.sum((x - xm) ** 2))
    s = float(np.sum((x - xm) * (y - ym)) / sxx)
    b = ym - s * xm
    n = x.size
    err = math.sqrt(float(np.sum((y - (s * x + b)) ** 2)) / (n - 2) / sxx) if n > 2 else math.nan
    return s, float(b), err


@dataclass(frozen=True)
class AxialDispersion:
    """The axial dispersion coefficient from the MSD (module docstring, :data:`FIT_RULE`).
    ``D`` [m^2/s]; taus [s] since a start time; MSDs [m^2]; nan where undefined."""

    D: float = math.nan
    D_err: float = math.nan          # the larger of the two below
    D_err_fit: float = math.nan      # standard error of the slope / 2
    D_err_blocks: float = math.nan   # sd of D over blocks of start times / sqrt(blocks)
    intercept: float = math.nan      # [m^2] of the fitted line
    fit_range: tuple = (math.nan, math.nan)   # [s] first and last tau fitted
    fit_lags: int = 0
    fit_rule: str = FIT_RULE
    start_time: float = math.nan     # simulated time of the first start frame [s]
    start_rule: str = ""
    saturation: float = math.nan     # 2 var(y) [m^2]
    margin: float = math.nan         # fitted starts lie this far inside the bed's ends [m]
    bed_ends: tuple = (math.nan, math.nan)   # [m] the centres' smallest and largest y
    particles: int = 0               # particles followed
    start_frames: int = 0            # start times of the fitted MSD
    interior_share: float = math.nan  # share of (particle, start) pairs inside the margin
    loglog_slope: float = math.nan   # of the fitted MSD against tau: 1 where it is diffusive
    tau: np.ndarray = field(default_factory=lambda: np.zeros(0))
    msd: np.ndarray = field(default_factory=lambda: np.zeros(0))           # all particles
    msd_interior: np.ndarray = field(default_factory=lambda: np.zeros(0))  # fitted (nan beyond the fit)
    reason: str = ""                 # why D is undefined, "" when it is not


def axial_dispersion(y, time, start_rule: str = "", bed_ends=None) -> AxialDispersion:
    """D from the axial positions ``y (F, P)`` [m] of P particles at the frame times
    ``time (F,)`` [s] (evenly spaced; every frame a start time), :data:`FIT_RULE`.

    ``bed_ends`` (lo, hi) [m]: the axial reach of the centres, by default the smallest and
    largest y seen.  A series too short or a bed too narrow for the rule gives nan with
    the ``reason``.
    """
    y = np.asarray(y)
    t = np.asarray(time, float)
    frames, n = y.shape if y.ndim == 2 else (0, 0)
    base = dict(start_rule=start_rule, particles=int(n), start_time=float(t[0]) if t.size else math.nan)
    if frames < MIN_MSD_FRAMES or n == 0:
        return AxialDispersion(**base, reason=f"only {frames} frames of {n} particles from the start of "
                                              f"the fit (at least {MIN_MSD_FRAMES} frames are needed)")
    yd = y.astype(float, copy=False)
    saturation = 2.0 * float(np.var(yd))
    lo, hi = (float(yd.min()), float(yd.max())) if bed_ends is None else (float(bed_ends[0]), float(bed_ends[1]))
    base.update(saturation=saturation, bed_ends=(lo, hi))
    lags = _lags(frames)
    tau = np.array([float(np.mean(t[k:] - t[:-k])) for k in lags])
    msd = np.array([float(np.mean((y[k:] - y[:-k]).astype(float) ** 2)) for k in lags])
    base.update(tau=tau, msd=msd)
    if not saturation > 0:
        return AxialDispersion(**base, reason="the particles do not move along the axis")
    # past the ballistic start: the first lag whose local log-log slope is <= BALLISTIC_SLOPE
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.diff(np.log(msd)) / np.diff(np.log(tau))
    first = int(np.argmax(slope <= BALLISTIC_SLOPE)) if np.any(slope <= BALLISTIC_SLOPE) else len(lags)
    below = msd <= FIT_SATURATION_SHARE * saturation
    last = int(np.argmin(below)) - 1 if not below.all() else len(lags) - 1
    if last - first + 1 < MIN_FIT_LAGS:
        why = (f"the MSD reaches {FIT_SATURATION_SHARE:.0%} of its saturation within "
               f"{tau[max(last, 0)]:.3g} s, before {MIN_FIT_LAGS} lags past the ballistic start: the frames "
               f"are too far apart (or the run too short) for the dispersion fit")
        return AxialDispersion(**base, reason=why)
    # the longest fitted lag whose interior still holds MIN_INTERIOR_SHARE of the starts
    for j in range(last, first + MIN_FIT_LAGS - 2, -1):
        fit = _interior_fit(y, t, lags, tau, first, j, lo, hi)
        if fit is not None:
            break
    else:
        return AxialDispersion(**base, reason=(
            f"the bed is too narrow along the axis: fewer than {MIN_INTERIOR_SHARE:.0%} of the particles "
            f"start {INTERIOR_SIGMAS:g} rms displacements from its ends even at the shortest fit"))
    return AxialDispersion(**base, **fit)


def _interior_fit(y, t, lags, tau, first, last, lo, hi):
    """The fit over lags[first..last] of the interior MSD, or None when the interior holds
    too few of the (particle, start) pairs."""
    k_hi = int(lags[last])
    starts = y.shape[0] - k_hi
    y0 = y[:starts].astype(float)
    room = np.minimum(y0 - lo, hi - y0)
    # margin from the all-particle MSD at the longest lag, then once more from the interior's
    sigma = math.sqrt(float(np.mean((y[k_hi:] - y[:-k_hi]).astype(float) ** 2)))
    for _ in range(2):
        margin = INTERIOR_SIGMAS * sigma
        inside = room >= margin
        share = float(inside.mean())
        if share < MIN_INTERIOR_SHARE:
            return None
        d2 = (y[k_hi:k_hi + starts] - y[:starts]).astype(float) ** 2
        sigma = math.sqrt(float(d2[inside].sum() / inside.sum()))
    use = lags[first:last + 1]
    blocks = np.array_split(np.arange(starts), min(MSD_BLOCKS, starts))
    per_start = np.empty((len(use), starts))
    for r, k in enumerate(use):
        d2 = (y[k:k + starts] - y[:starts]).astype(float) ** 2
        per_start[r] = np.where(inside, d2, 0.0).sum(axis=1)
    count = inside.sum(axis=1).astype(float)
    msd_int = per_start.sum(axis=1) / count.sum()
    tt = tau[first:last + 1]
    s, b, s_err = _line(tt, msd_int)
    d_blocks = []
    for blk in blocks:
        c = count[blk].sum()
        if c > 0:
            d_blocks.append(0.5 * _line(tt, per_start[:, blk].sum(axis=1) / c)[0])
    err_blocks = (float(np.std(d_blocks, ddof=1)) / math.sqrt(len(d_blocks)) if len(d_blocks) >= 3
                  else math.nan)
    err_fit = 0.5 * s_err
    errs = [e for e in (err_fit, err_blocks) if math.isfinite(e)]
    interior = np.full(len(lags), np.nan)
    interior[first:last + 1] = msd_int
    with np.errstate(divide="ignore", invalid="ignore"):
        loglog = float(np.polyfit(np.log(tt), np.log(msd_int), 1)[0]) if np.all(msd_int > 0) else math.nan
    return dict(loglog_slope=loglog, D=0.5 * s, D_err=max(errs) if errs else math.nan, D_err_fit=err_fit, D_err_blocks=err_blocks,
                intercept=b, fit_range=(float(tt[0]), float(tt[-1])), fit_lags=len(use), margin=margin,
                start_frames=int(starts), interior_share=share, msd_interior=interior)


# --------------------------------------------------------------------- the run
@dataclass(frozen=True)
class Colouring:
    """One colouring's Lacey index over the run; ``time`` [s] since the colouring."""

    name: str
    rule: str
    split: float                     # the median [m]
    time: np.ndarray
    lacey: np.ndarray
    mean_count: np.ndarray           # particles per counted cell
    cells: np.ndarray                # counted cells
    t90: float = math.nan            # [s] since the colouring, nan if not reached
    lacey_final: float = math.nan
    random_sd: float = math.nan      # scatter of M of a random bed with the last frame's cells


@dataclass(frozen=True)
class MixingAnalysis:
    """A drum run's mixing analysed (module docstring)."""

    source: str
    n_particles: int                 # moving particles coloured
    particle_size: float             # bounding diameter [m]
    cell_size: float                 # [m]
    cell_rule: str
    min_cell_count: int
    colouring_time: float            # simulated time of the colouring frame [s]
    colouring_rule: str
    mixed_level: float
    colourings: dict                 # name -> Colouring
    axial_dispersion: AxialDispersion
    warnings: tuple = ()

    @property
    def scalars(self) -> dict:
        """The outputs a sweep records: ``t90_axial``, ``t90_side`` [s],
        ``axial_dispersion``, ``axial_dispersion_err`` [m^2/s]."""
        c = self.colourings
        return {"t90_axial": c["axial"].t90 if "axial" in c else math.nan,
                "t90_side": c["side"].t90 if "side" in c else math.nan,
                "axial_dispersion": self.axial_dispersion.D,
                "axial_dispersion_err": self.axial_dispersion.D_err}

    def to_dict(self) -> dict:
        """JSON-serialisable: arrays as lists, nan as None."""
        from .analysis import json_clean
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("colourings", "axial_dispersion")}
        d["colourings"] = {k: {f: getattr(c, f) for f in c.__dataclass_fields__ if f != "name"}
                           for k, c in self.colourings.items()}
        a = self.axial_dispersion
        d["axial_dispersion"] = {f: getattr(a, f) for f in a.__dataclass_fields__}
        return json_clean(d)


def analyze_mixing(path_or_file, cell_size: float | None = None, drum=None) -> MixingAnalysis:
    """Analyse the mixing of an HDF5 drum run (a path or an open h5py.File).

    Parameters
    ----------
    cell_size : float [m], optional
        Side of the cubic sample cells; default :data:`DEFAULT_CELL_DIAMETERS` bounding
        diameters of the particle.
    drum : pancoat.core.analysis.RunAnalysis, optional
        The run's drum analysis: its steady state, when it found one, is where the start
        times of the axial MSD begin (else at the start of rotation).

    Raises
    ------
    MixingAnalysisError
        Unreadable file, no [drum], no frames or no positions.
    ValueError
        ``cell_size`` not > 0.
    """
    from .analysis import with_run_file
    if cell_size is not None and not (math.isfinite(cell_size) and cell_size > 0):
        raise ValueError(f"cell_size = {cell_size!r}: must be a length > 0 [m]")
    return with_run_file(path_or_file, lambda f: _analyze(f, cell_size, drum), MixingAnalysisError)


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def _bounding_diameter(scene: dict, f, warnings: list) -> float:
    """2 x the shape's bounding radius (a multi-sphere tablet: its tablet's), else the
    file's /particles diameter."""
    from .shapes import SHAPES
    part = scene.get("particles", {})
    shape = str(part.get("shape", ""))
    cls = SHAPES.get("tablet" if shape == "multisphere" else shape)
    try:
        return 2.0 * float(cls(**{k: float(part[k]) for k in cls.scene_keys}).bounding_radius)
    except (AttributeError, KeyError, TypeError, ValueError) as e:
        d = float(f["particles"].attrs.get("diameter", math.nan)) if "particles" in f else math.nan
        warnings.append(f"the scene's [particles] gives no {shape or 'particle'} shape ({e}): the particle size "
                        f"is its diameter, {d * 1e3:.4g} mm")
        return d


def _analyze(f, cell_size, drum) -> MixingAnalysis:
    try:
        scene = tomllib.loads(_text(f.attrs["scene"]))
    except (KeyError, tomllib.TOMLDecodeError) as e:
        raise MixingAnalysisError(f"{f.filename}: no readable scene attribute ({e})") from None
    if not scene.get("drum"):
        raise MixingAnalysisError(f"{f.filename}: the scene has no [drum]; the mixing analysis does not apply")
    if "frames" not in f or "time" not in f["frames"] or f["frames/time"].shape[0] == 0:
        raise MixingAnalysisError(f"{f.filename}: no frames recorded")
    if "position" not in f["frames"]:
        raise MixingAnalysisError(f"{f.filename}: the frames hold no position (the scene's [output].fields "
                                  f"left it out); the mixing analysis needs it")
    warnings: list[str] = []
    time = f["frames/time"][()]
    posd = f["frames/position"]
    nf = min(len(time), posd.shape[0])
    time = time[:nf]
    moving = ~f["particles/fixed"][()].astype(bool) if "particles" in f and "fixed" in f["particles"] \
        else np.ones(posd.shape[1], bool)
    if moving.shape[0] != posd.shape[1]:
        moving = np.ones(posd.shape[1], bool)
    n = int(moving.sum())
    size = _bounding_diameter(scene, f, warnings)
    if cell_size is None:
        if not (math.isfinite(size) and size > 0):
            raise MixingAnalysisError(f"{f.filename}: no particle size to choose the sample cells from; "
                                      f"give the cell size")
        cell_size = DEFAULT_CELL_DIAMETERS * size
        cell_rule = f"{DEFAULT_CELL_DIAMETERS:g} bounding diameters of the particle"
    else:
        cell_rule = "as asked"
    cell_rule = (f"cubes of side {cell_size * 1e3:.4g} mm ({cell_rule}), fixed in the lab frame; a cell "
                 f"counts when it holds at least {MIN_CELL_COUNT} particles")
    rot0 = float(f.attrs.get("rotation_start", 0.0))
    tol = 1e-9 * max(1.0, abs(rot0))
    after = np.nonzero(time >= rot0 - tol)[0]
    if after.size == 0:
        raise MixingAnalysisError(f"{f.filename}: no frame at or after the start of rotation (t = {rot0:.4g} s)")
    i0 = int(after[0])
    t_col = float(time[i0])
    colouring_rule = (f"{COLOURING_RULE}, t = {t_col:.4g} s " +
                      ("(the fill settled, the drum not yet turning)" if i0 > 0 else
                       "(the first frame: no settle frames before it)"))
    if n == 0:
        raise MixingAnalysisError(f"{f.filename}: no moving particles to colour")
    if n < MIN_PARTICLES:
        warnings.append(f"only {n} moving particles (fewer than {MIN_PARTICLES}): the Lacey index is mostly "
                        f"sampling noise and the MSD is poorly averaged")
    if nf - i0 < 2:
        warnings.append(f"only {nf - i0} frame from the start of rotation: no mixing to follow")

    # the start of the MSD's start times: the steady state, else the start of rotation
    if drum is not None and getattr(drum, "steady", False) and math.isfinite(drum.steady_time):
        msd_from = rot0 + float(drum.steady_time)
        start_rule = f"start times from the steady state on (t >= {msd_from:.4g} s, the drum analysis')"
    else:
        msd_from = rot0
        start_rule = (f"start times from the start of rotation on (t >= {rot0:.4g} s): "
                      + ("the drum analysis found no steady state" if drum is not None else "no drum analysis given"))
    j0 = max(i0, int(np.searchsorted(time, msd_from - tol)))
    idx = np.nonzero(moving)[0]
    follow = idx if n <= MSD_MAX_PARTICLES else idx[np.linspace(0, n - 1, MSD_MAX_PARTICLES).round().astype(int)]
    if n > MSD_MAX_PARTICLES:
        start_rule += f"; {MSD_MAX_PARTICLES} of the {n} particles followed (evenly spaced indices)"
    y_follow = np.empty((max(nf - j0, 0), len(follow)), np.float32)

    first = posd[i0][moving]
    if not np.isfinite(first).all():
        raise MixingAnalysisError(f"{f.filename}: non-finite positions at the colouring frame (t = {t_col:.4g} s)")
    setup = {k: colour_halves(first, k) for k in COLOURINGS}
    series = {k: np.full((nf - i0, 3), np.nan) for k in COLOURINGS}   # index, mean count, cells
    nonfinite = 0
    for i in range(i0, nf):
        p_all = posd[i]
        p = p_all[moving]
        bad = ~np.isfinite(p).all(axis=1)
        nonfinite = max(nonfinite, int(bad.sum()))
        for k, (colour, _, origin, _) in setup.items():
            s = lacey_frame(p, colour, cell_size, origin)
            series[k][i - i0] = (s.index, s.mean_count, s.cells)
        if i >= j0:
            y_follow[i - j0] = p_all[follow, 1]
    if nonfinite:
        warnings.append(f"up to {nonfinite} particles per frame have non-finite positions: left out of the cells")
    t_rel = time[i0:] - t_col
    colourings = {}
    for k, (_, split, _, rule) in setup.items():
        m, mc, cells = series[k].T
        finite = np.isfinite(m)
        last = int(np.nonzero(finite)[0][-1]) if finite.any() else -1
        if not finite.any():
            warnings.append(f"{k} colouring: no frame has a sample cell of at least {MIN_CELL_COUNT} particles "
                            f"of both colours (cells of {cell_size * 1e3:.4g} mm): no Lacey index")
        elif np.mean(mc[finite]) < 2 * MIN_CELL_COUNT:
            warnings.append(f"{k} colouring: only {np.mean(mc[finite]):.3g} particles per counted cell on "
                            f"average: the Lacey index is noisy (a larger cell helps)")
        colourings[k] = Colouring(
            name=k, rule=rule, split=split, time=t_rel, lacey=m, mean_count=mc, cells=cells.astype(int),
            t90=time_to_mixed(t_rel, m), lacey_final=float(m[last]) if last >= 0 else math.nan,
            random_sd=random_lacey_sd(int(cells[last]), float(mc[last])) if last >= 0 else math.nan)
    r0 = colourings["radial"].lacey[0] if len(colourings["radial"].lacey) else math.nan
    if math.isfinite(r0) and r0 > 0.2:
        warnings.append(f"radial colouring: the cubic cells straddle the split's cylinder, so M starts at "
                        f"{r0:.2f}; its t90 is not comparable with the others'")

    width = float(scene["drum"].get("width", math.nan))
    ends = None
    if np.isfinite(y_follow).any():
        lo, hi = float(np.nanmin(y_follow)), float(np.nanmax(y_follow))
        if math.isfinite(width):
            lo, hi = max(lo, -0.5 * width), min(hi, 0.5 * width)
        ends = (lo, hi)
    if len(time) - j0 >= 3:
        dt = np.diff(time[j0:])
        if dt.max() - dt.min() > 0.01 * float(np.mean(dt)):
            warnings.append("the frames are unevenly spaced: the MSD's lags are in frames, each tau their mean time")
    good = np.isfinite(y_follow).all(axis=0)
    if not good.all():
        warnings.append(f"{int((~good).sum())} particles with non-finite positions are left out of the MSD")
        y_follow = y_follow[:, good]
    disp = axial_dispersion(y_follow, time[j0:], start_rule, bed_ends=ends)
    if disp.reason:
        warnings.append(f"no axial dispersion coefficient: {disp.reason}")
    elif not abs(disp.loglog_slope - 1.0) <= LINEAR_SLOPE_TOL:
        warnings.append(f"the fitted MSD grows as tau^{disp.loglog_slope:.2f}, not as tau: the particles' axial "
                        f"motion is not yet diffusive over the fit range, so D depends on that range "
                        f"(a longer run with more frames, or a wider bed, fits further)")
    return MixingAnalysis(source=str(f.filename), n_particles=n, particle_size=size, cell_size=float(cell_size),
                          cell_rule=cell_rule, min_cell_count=MIN_CELL_COUNT, colouring_time=t_col,
                          colouring_rule=colouring_rule, mixed_level=MIXED_LEVEL, colourings=colourings,
                          axial_dispersion=disp, warnings=tuple(warnings))
