"""Spray nozzles and coating by ray casting: the scene's [[spray]] guns made into rays,
cast every deposition interval, and the mass each particle collects.

Toschkoff et al. 2013 (Chem. Eng. Sci. 101): each gun sends rays over its pattern; a
particle collects the rays that hit it first.  Every ray carries the same mass of solids
(``ray_mass``), so hits are counted as integers and the mass balance, emitted = on
particles + on walls + missed, holds exactly by construction.

Per cast (``Coater.cast``, called by the simulation between steps):

1. each active gun draws its rays (``gun_rays``): stratified candidates (a Latin
   square over the unit square mapped onto the pattern's tangent-plane ellipse), seeded
   by (run.seed, gun, cast) so that a run and its resume draw the same rays, accepted
   with the pattern's mass per solid angle (uniform: cos^3 of the angle from the aim,
   the Jacobian of the tangent plane; times the Gaussian or the measured profile);
2. the compiled tracer (core/_spray.pyx ``RayTracer``) finds each ray's first surface:
   exact on the tablet's three spheres, analytic on spheres, capsules and walls, walking a
   cell grid over the particles;
3. the hits are added per particle, per region (upper cap, lower cap, band) and per
   body-frame map bin (core/spray_bins.py);
4. spray-zone passes are tracked two ways: by the rays (a particle hit in a cast is in
   the zone) and geometrically (top-layer particles of the fitted bed surface,
   core/analysis.py ``surface_frame``, whose centre lies inside a gun's pattern), as the
   residence-time studies (Kalbag et al. 2008) define the zone.

Not modelled: drying, spray drying, overwetting, air flow, droplet size.  In this ray
model the inter-tablet CoV does not depend on the spray rate (the rate only scales the
mass).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scene import SPRAY_STEADY_MIN, SPRAY_STEADY_TURN, Scene
from .analysis import MIN_PARTICLES
from .simulation import NumericalFailure

#: coating.interval = "auto": this share of the shorter of d / v_surface and the spray
#: zone's residence time, with v_surface estimated as AUTO_SURFACE_SPEED x the wall speed
AUTO_INTERVAL_SHARE = 0.1
AUTO_SURFACE_SPEED = 2.0
#: coating.rays = "auto": enough rays for AUTO_HITS_PER_BIN hits per map bin per particle
#: by the end of the spray, taking AUTO_CATCH of the rays to land on particles ...
AUTO_HITS_PER_BIN = 100
AUTO_CATCH = 0.5
#: ... within these bounds per cast of the smallest gun
AUTO_RAYS_MIN, AUTO_RAYS_MAX = 256, 200_000
#: a pass ends after this many casts in a row out of the zone (one missed cast, a ray gap
#: or a top-layer flicker, does not split a pass)
PASS_GAP = 2
#: target codes of core/_spray.pyx
TARGET_DRUM, TARGET_END_WALL, TARGET_FLOOR, TARGET_MISSED = -1, -2, -3, -4
#: columns of Coater.nozzle_counts
NOZZLE_COLUMNS = ("emitted", "particles", "drum_wall", "end_walls", "floor", "missed")


class SprayPlacementError(NumericalFailure):
    """A gun_to_bed nozzle finds no bed surface at its start, or lands outside the drum
    above it: the run stops as failed, saying what to change."""

    def __init__(self, what: str, advice: str, time: float = math.nan):
        super().__init__(what, advice, time)


# ------------------------------------------------------------------------ nozzles
@dataclass(frozen=True)
class Nozzle:
    """One gun, resolved in the lab frame.

    ``along`` and ``across`` complete ``direction`` to an orthonormal frame; a ray at
    tangent-plane coordinates (X, Y) points along direction + X along + Y across."""

    index: int
    position: np.ndarray
    direction: np.ndarray
    along: np.ndarray
    across: np.ndarray
    pattern: str
    tan_half: tuple               # tan of the half-angles (along, across)
    distribution: str
    sigma_rad: tuple | None
    profile: tuple                # (angles [rad], weights normalised to max 1)
    solids_rate: float            # kg/s
    start: float                  # s
    stop: float                   # s

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Which points [m] (K, 3) lie inside the pattern seen from the nozzle."""
        return inside_pattern(points, self.position, self.direction, self.along, self.across, self.tan_half)


def inside_pattern(points, position, direction, along, across, tan_half) -> np.ndarray:
    """Which ``points`` (K, 3) [m] lie inside the elliptical cone of a gun at ``position``
    aimed along ``direction``, its frame (along, across) and tan of its half-angles."""
    rel = np.asarray(points, float) - np.asarray(position, float)
    fwd = rel @ np.asarray(direction, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (rel @ np.asarray(along, float)) / fwd / tan_half[0]
        y = (rel @ np.asarray(across, float)) / fwd / tan_half[1]
    return (fwd > 0) & (x * x + y * y <= 1.0)


def _frame(direction, along_hint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    a = np.asarray(along_hint, float)
    a = a - (a @ d) * d
    if np.linalg.norm(a) < 1e-6:
        a = np.array([1.0, 0.0, 0.0]) - d[0] * d
        if np.linalg.norm(a) < 1e-6:
            a = np.array([0.0, 0.0, 1.0]) - d[2] * d
    a = a / np.linalg.norm(a)
    return d, a, np.cross(d, a)


def start_time(spray, scene: Scene, rotation_start: float) -> float:
    """When a gun starts [s]: its number, or "settled" (the drum starts turning), or
    "steady" (SPRAY_STEADY_TURN of a revolution later, at least SPRAY_STEADY_MIN)."""
    if not isinstance(spray.start, str):
        return float(spray.start)
    drum = scene.drum
    if drum is None:
        return 0.0
    if spray.start == "settled":
        return rotation_start
    turn = SPRAY_STEADY_TURN * 60.0 / abs(drum.speed_rpm) if drum.speed_rpm else 0.0
    return rotation_start + max(SPRAY_STEADY_MIN, turn)


def _profile(spray) -> tuple:
    if not spray.profile_table:
        return (np.zeros(0), np.zeros(0))
    a = np.radians([r[0] for r in spray.profile_table])
    w = np.asarray([r[1] for r in spray.profile_table], float)
    return (a, w / w.max())


def bed_surface_estimate(scene: Scene):
    """(point (x, z), unit downhill direction, unit up normal) of a level bed holding the
    scene's particles: the gun_to_bed placement drawn before a run."""
    from .analysis import segment_fill
    drum = scene.drum
    part = scene.particles
    from .scene import DEFAULT_PACKING_FRACTION
    n = scene.particle_count
    fill = min(0.95, n * part.geometry.volume / (DEFAULT_PACKING_FRACTION * drum.volume)) if n else 0.0
    lo, hi = -drum.radius, drum.radius
    for _ in range(60):                      # the level whose segment holds the fill
        mid = 0.5 * (lo + hi)
        if segment_fill(mid, drum.radius) < fill:
            lo = mid
        else:
            hi = mid
    return np.array([0.0, 0.5 * (lo + hi)]), np.array([1.0, 0.0]), np.array([0.0, 1.0])


def place(spray, index: int, scene: Scene, surface=None, rotation_start: float = 0.0) -> Nozzle:
    """The gun of ``spray`` resolved: by position and direction, or by ``gun_to_bed`` from
    ``surface`` (a FrameSurface of core/analysis.py: its chord's midpoint and up normal;
    None: the level-bed estimate).  SprayPlacementError when it lands outside the drum."""
    if spray.gun_to_bed is None:
        pos = np.asarray(spray.position, float)
        d = np.asarray(spray.direction, float)
    else:
        if surface is None:
            p0, _, n_up = bed_surface_estimate(scene)
        else:
            a, b = (np.asarray(c, float) for c in surface.chord)
            p0 = 0.5 * (a + b)
            u = np.asarray(surface.line_dir, float)
            n_up = np.array([-u[1], u[0]])
            if n_up[1] < 0:
                n_up = -n_up
        xz = p0 + spray.gun_to_bed * n_up
        pos = np.array([xz[0], spray.axial_position, xz[1]])
        d = -np.array([n_up[0], 0.0, n_up[1]])
        drum = scene.drum
        r = math.hypot(pos[0], pos[2])
        if r >= drum.radius:
            raise SprayPlacementError(
                f"spray[{index}].gun_to_bed = {spray.gun_to_bed:g} m puts the nozzle {1e3 * (r - drum.radius):.3g} mm "
                f"outside the drum above this bed (its surface lies {1e3 * (drum.radius - float(np.hypot(*p0))):.3g} mm "
                f"from the wall at mid-chord)", "Lower spray.gun_to_bed, or give position and direction.")
    d, along, across = _frame(d, spray.fan_along)
    half = spray.half_angles
    sigma = None if spray.sigma_deg is None else tuple(math.radians(s) for s in spray.sigma_deg)
    return Nozzle(index, pos, d, along, across, spray.pattern,
                  (math.tan(math.radians(half[0])), math.tan(math.radians(half[1]))),
                  spray.distribution, sigma, _profile(spray), spray.solids_rate,
                  start_time(spray, scene, rotation_start), float(spray.stop))


def nozzle_geometry(scene: Scene, rotation_start: float = 0.0) -> list[Nozzle]:
    """The scene's guns resolved for drawing before a run (gun_to_bed over a level bed)."""
    out = []
    for i, sp in enumerate(scene.sprays):
        try:
            out.append(place(sp, i, scene, None, rotation_start))
        except SprayPlacementError:
            continue
    return out


# ---------------------------------------------------------------------- ray draws
def _concentric_disc(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shirley-Chiu map of the unit square onto the unit disc (area-preserving, keeps
    strata compact)."""
    a, b = 2.0 * u - 1.0, 2.0 * v - 1.0
    first = np.abs(a) > np.abs(b)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(first, a, b)
        phi = np.where(first, (math.pi / 4) * (b / a), (math.pi / 2) - (math.pi / 4) * (a / b))
    phi = np.where((a == 0) & (b == 0), 0.0, phi)
    return r * np.cos(phi), r * np.sin(phi)


def _acceptance(nz: Nozzle, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Mass per solid angle at tangent-plane point (X, Y), relative to its largest value
    over the pattern: the cos^3 Jacobian times the distribution's weight."""
    q = 1.0 + X * X + Y * Y
    w = q ** -1.5
    if nz.distribution == "gaussian":
        sa, sc = nz.sigma_rad
        w = w * np.exp(-0.5 * ((np.arctan(X) / sa) ** 2 + (np.arctan(Y) / sc) ** 2))
    elif nz.distribution == "csv":
        ang, wt = nz.profile
        theta = np.arctan(np.abs(X)) if nz.pattern == "fan" else np.arctan(np.sqrt(X * X + Y * Y))
        w = w * np.interp(theta, ang, wt)
    return w


def gun_rays(nz: Nozzle, count: int, seed: int, cast: int, out_dir: np.ndarray) -> None:
    """``count`` ray directions of gun ``nz`` for cast number ``cast`` into ``out_dir``
    (count, 3).  Candidates come in batches stratified as a Latin square over the unit
    square (in random order), mapped to the disc and onto the pattern's ellipse in the
    tangent plane; each is accepted with the pattern's weight (``_acceptance``), and the
    first ``count`` accepted are kept: a random subset of stratified draws, so the
    accepted rays follow the pattern's mass per solid angle exactly.  A uniform cone
    needs no rejection: cos(theta) uniform on [cos(half-angle), 1] and the azimuth uniform
    are its exact inverse, one ray per stratum."""
    rng = np.random.default_rng([int(seed), 7919, int(nz.index), int(cast)])
    if nz.pattern == "cone" and nz.distribution == "uniform":
        # exact inverse of the cone's solid-angle distribution: every stratum one ray
        u = (rng.permutation(count) + rng.random(count)) / count
        v = (rng.permutation(count) + rng.random(count)) / count
        cos_t = 1.0 - u * (1.0 - 1.0 / math.sqrt(1.0 + nz.tan_half[0] ** 2))
        tan_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t)) / cos_t
        X, Y = tan_t * np.cos(2 * math.pi * v), tan_t * np.sin(2 * math.pi * v)
    else:
        X, Y = _accepted(nz, count, rng)
    d = nz.direction[None, :] + X[:, None] * nz.along[None, :] + Y[:, None] * nz.across[None, :]
    out_dir[:] = d / np.linalg.norm(d, axis=1)[:, None]


def _accepted(nz: Nozzle, count: int, rng) -> tuple[np.ndarray, np.ndarray]:
    X = np.empty(count)
    Y = np.empty(count)
    got, share = 0, 0.7
    while got < count:
        m = int((count - got) / share * 1.1) + 16
        u = (rng.permutation(m) + rng.random(m)) / m
        v = (rng.permutation(m) + rng.random(m)) / m
        dx, dy = _concentric_disc(u, v)
        x, y = dx * nz.tan_half[0], dy * nz.tan_half[1]
        ok = np.nonzero(rng.random(m) <= _acceptance(nz, x, y))[0]
        share = max(0.05, ok.size / m)
        ok = ok[:count - got]
        X[got:got + ok.size], Y[got:got + ok.size] = x[ok], y[ok]
        got += ok.size
    return X, Y


# ------------------------------------------------------------------ auto settings
def auto_interval(scene: Scene, dt: float) -> tuple[float, str]:
    """coating.interval = "auto" [s] and why: AUTO_INTERVAL_SHARE of d / v_surface, with
    v_surface = AUTO_SURFACE_SPEED x the drum's wall speed (without a turning drum the
    speed of a fall through one size, sqrt(g d)); d the equal-volume diameter.  A pass
    through the zone lasts at least d / v_surface, so the interval is also at most that
    share of the residence time."""
    d = scene.particles.geometry.equivalent_diameter
    drum = scene.drum
    if drum is not None and drum.speed_rpm:
        v = AUTO_SURFACE_SPEED * abs(drum.omega) * drum.radius
        why = f"{AUTO_SURFACE_SPEED:g} x wall speed {abs(drum.omega) * drum.radius * 1e3:.3g} mm/s"
    else:
        v = math.sqrt(float(np.linalg.norm(scene.gravity)) * d) or 1.0
        why = "sqrt(g d)"
    iv = AUTO_INTERVAL_SHARE * d / v
    return iv, f"{AUTO_INTERVAL_SHARE:g} d / v_surface, d = {d * 1e3:.3g} mm, v_surface ~ {v * 1e3:.3g} mm/s ({why})"


def auto_rays(n: int, bins: int, casts: int) -> tuple[int, str]:
    """coating.rays = "auto": AUTO_HITS_PER_BIN hits per map bin per particle over the
    spray's ``casts``, with AUTO_CATCH of the rays on particles."""
    want = math.ceil(AUTO_HITS_PER_BIN * max(n, 1) * bins / (AUTO_CATCH * max(casts, 1)))
    rays = int(min(AUTO_RAYS_MAX, max(AUTO_RAYS_MIN, want)))
    why = (f"{AUTO_HITS_PER_BIN} hits per bin per particle over {casts} casts "
           f"(taking {AUTO_CATCH:.0%} of the rays to land on particles)")
    if rays < want:
        why += f"; capped at {AUTO_RAYS_MAX} (the target needs {want})"
    return rays, why


# ------------------------------------------------------------------------ coater
class _Passes:
    """Spray-zone passes of each particle: a pass starts at the first cast that finds it
    in the zone and ends after PASS_GAP casts in a row without; closed passes are kept as
    (particle, t_in, t_out, hits) with t_out = the last cast in the zone + the interval
    and hits = the rays it collected from its first to its last cast in the zone."""

    COLUMNS = ("particle", "t_in", "t_out", "hits")

    def __init__(self, n: int):
        self.t_in = np.full(n, np.nan)
        self.last = np.full(n, np.nan)
        self.out_casts = np.zeros(n, np.int64)
        self.hits_in = np.zeros(n, np.int64)      # the particle's hits before its pass began
        self.hits_last = np.zeros(n, np.int64)    # ... and after its last cast in the zone
        self.closed: list[np.ndarray] = []

    def update(self, inside: np.ndarray, t: float, interval: float, hits: np.ndarray,
               cast_hits: np.ndarray) -> None:
        """One cast at ``t``: ``inside`` the zone now; ``hits`` the particles' hits after
        the cast, ``cast_hits`` this cast's share of them."""
        open_ = ~np.isnan(self.t_in)
        start = inside & ~open_
        self.t_in[start] = t
        self.hits_in[start] = hits[start] - cast_hits[start]
        self.last[inside] = t
        self.hits_last[inside] = hits[inside]
        self.out_casts[inside] = 0
        away = open_ & ~inside
        self.out_casts[away] += 1
        done = np.nonzero(away & (self.out_casts >= PASS_GAP))[0]
        if done.size:
            self.closed.append(np.stack([done.astype(float), self.t_in[done], self.last[done] + interval,
                                         (self.hits_last[done] - self.hits_in[done]).astype(float)], axis=1))
            self.t_in[done] = np.nan
            self.out_casts[done] = 0

    def table(self) -> np.ndarray:
        return np.concatenate(self.closed) if self.closed else np.zeros((0, len(self.COLUMNS)))

    def state(self, prefix: str) -> dict:
        return {f"{prefix}t_in": self.t_in, f"{prefix}last": self.last, f"{prefix}out_casts": self.out_casts,
                f"{prefix}hits_in": self.hits_in, f"{prefix}hits_last": self.hits_last,
                f"{prefix}closed": self.table()}

    def set_state(self, prefix: str, d: dict) -> None:
        for k in ("t_in", "last", "out_casts", "hits_in", "hits_last"):
            getattr(self, k)[...] = d[f"{prefix}{k}"]
        tab = np.asarray(d[f"{prefix}closed"], float).reshape(-1, len(self.COLUMNS))
        self.closed = [tab] if len(tab) else []


class Coater:
    """The coating state of a run and its casts (see the module docstring).

    Built by the Simulation when the scene has [[spray]]; ``cast_every`` steps it calls
    :meth:`cast`.  Everything counted is an integer number of rays of ``ray_mass`` kg."""

    def __init__(self, sim):
        from ._spray import RayTracer, kernel_shape
        from .spray_bins import layout_for
        scene = self.scene = sim.scene
        self.sim = sim
        co = scene.coating
        geom = scene.particles.geometry
        n = self.n = sim.n
        self.dt = sim.dt
        self.rotation_start = getattr(sim, "rotation_start", 0.0)
        self.total = getattr(sim, "total_duration", scene.run.duration)
        self.sprays = scene.sprays
        self.nozzles = [place(sp, i, scene, None, self.rotation_start) for i, sp in enumerate(scene.sprays)]
        self.placed = [sp.gun_to_bed is None for sp in scene.sprays]
        if co.interval == "auto":
            iv, self.interval_reason = auto_interval(scene, sim.dt)
        else:
            iv, self.interval_reason = co.interval, "set"
        self.cast_every = max(1, int(round(iv / sim.dt)))
        self.interval = self.cast_every * sim.dt
        self.layout = layout_for(geom, co.map_sectors)
        t0 = min(nz.start for nz in self.nozzles)
        t1 = min(self.total, max(nz.stop for nz in self.nozzles))
        self.casts_expected = max(0, int(math.ceil((t1 - t0) / self.interval - 1e-9)))
        if co.rays == "auto":
            base, self.rays_reason = auto_rays(n, self.layout.n_bins, self.casts_expected)
        else:
            base, self.rays_reason = int(co.rays), "set"
        smallest = min(nz.solids_rate for nz in self.nozzles)
        self.ray_mass = smallest * self.interval / base
        self.rays = [max(1, int(round(nz.solids_rate * self.interval / self.ray_mass))) for nz in self.nozzles]
        k = len(self.nozzles)
        total_rays = sum(self.rays)
        self.hits = np.zeros(n, np.int64)
        self.region_hits = np.zeros((n, 3), np.int64)
        self.map_hits = np.zeros((n, self.layout.n_bins), np.int64)
        self.nozzle_counts = np.zeros((k, len(NOZZLE_COLUMNS)), np.int64)
        self.casts = 0
        self.cast_seconds = 0.0
        self.rays_passes = _Passes(n)
        self.zone_passes = _Passes(n)
        self.film_density = co.film_density
        drum = scene.drum
        floor = None if scene.floor is None else (tuple(scene.floor.point), tuple(scene.floor.normal))
        self.tracer = RayTracer(n, kernel_shape(geom), drum.radius if drum else 0.0, drum.width if drum else 0.0, floor,
                                threads=scene.run.threads)
        self._origin = np.empty((total_rays, 3))
        self._dir = np.empty((total_rays, 3))
        self._target = np.empty(total_rays, np.int32)
        self._t = np.empty(total_rays)
        self._body = np.empty((total_rays, 3))
        self._region = np.empty(total_rays, np.int8)
        self.seed = scene.run.seed

    # ---------------------------------------------------------------- schedule
    def due(self, step: int) -> bool:
        return step % self.cast_every == 0 and any(self._active(step * self.dt))

    def next_cast_step(self, step: int) -> int:
        """The first cast step after ``step``."""
        return (step // self.cast_every + 1) * self.cast_every

    def _active(self, t: float) -> list[bool]:
        # a cast at t deposits what the guns emit over [t, t + interval)
        return [nz.start <= t + 1e-12 and t < min(nz.stop, self.total) - 1e-12 for nz in self.nozzles]

    # ------------------------------------------------------------------- casting
    def cast(self, t: float) -> None:
        """One cast at simulated time ``t`` on the simulation's current state."""
        import time as _time
        t_wall = _time.perf_counter()
        st = self.sim.state
        active = self._active(t)
        # the fitted bed surface: where gun_to_bed guns go, and the geometric spray zone
        surface = self._surface() if self.scene.drum is not None else None
        for i, sp in enumerate(self.sprays):
            if active[i] and not self.placed[i]:
                if surface is None or not surface.ok:
                    why = surface.reason if surface is not None else "no drum"
                    raise SprayPlacementError(f"spray[{i}].gun_to_bed finds no bed surface to place the nozzle on "
                                              f"({why})", "Give the gun a position and direction instead.", t)
                self.nozzles[i] = place(sp, i, self.scene, surface, self.rotation_start)
                self.placed[i] = True
        lo = 0
        spans = []
        for i, nz in enumerate(self.nozzles):
            k = self.rays[i]
            if active[i]:
                self._origin[lo:lo + k] = nz.position
                gun_rays(nz, k, self.seed, self.casts, self._dir[lo:lo + k])
                spans.append((i, lo, lo + k))
                lo += k
        if lo == 0:
            return
        tgt = self._target[:lo]
        self.tracer.trace(st["position"], st["orientation"], self._origin[:lo], self._dir[:lo], tgt,
                          self._t[:lo], self._body[:lo], self._region[:lo])
        on = tgt >= 0
        who = tgt[on].astype(np.intp)
        reg = self._region[:lo][on].astype(np.intp)
        n, nb = self.n, self.layout.n_bins
        cast_hits = np.bincount(who, minlength=n)
        self.hits += cast_hits
        self.region_hits += np.bincount(who * 3 + reg, minlength=3 * n).reshape(n, 3)
        bins = self.layout.bin_of(self._body[:lo][on], reg)
        self.map_hits += np.bincount(who * nb + bins, minlength=n * nb).reshape(n, nb)
        for i, a, b in spans:
            seg = tgt[a:b]
            c = self.nozzle_counts[i]
            c[0] += b - a
            c[1] += int(np.count_nonzero(seg >= 0))
            c[2] += int(np.count_nonzero(seg == TARGET_DRUM))
            c[3] += int(np.count_nonzero(seg == TARGET_END_WALL))
            c[4] += int(np.count_nonzero(seg == TARGET_FLOOR))
            c[5] += int(np.count_nonzero(seg == TARGET_MISSED))
        self.rays_passes.update(cast_hits > 0, t, self.interval, self.hits, cast_hits)
        if surface is not None and surface.ok:
            inside = np.zeros(n, bool)
            top = np.asarray(surface.top, np.intp)
            for i, nz in enumerate(self.nozzles):
                if active[i]:
                    inside[top[nz.inside(st["position"][top])]] = True
            self.zone_passes.update(inside, t, self.interval, self.hits, cast_hits)
        self.casts += 1
        self.cast_seconds += _time.perf_counter() - t_wall

    def _surface(self):
        from .analysis import surface_frame
        st, drum = self.sim.state, self.scene.drum
        if self.n < MIN_PARTICLES:
            return None
        return surface_frame(st["position"], st["velocity"], drum.radius,
                             self.scene.particles.geometry.equivalent_diameter, width=drum.width,
                             omega=self.sim.omega)

    # ------------------------------------------------------------------ results
    def mass(self) -> np.ndarray:
        """Solids on each particle [kg]."""
        return self.hits * self.ray_mass

    def frame(self) -> dict:
        return dict(hits=self.hits.copy(), region_hits=self.region_hits.copy(),
                    nozzle_counts=self.nozzle_counts.copy(), casts=self.casts)

    # ------------------------------------------------------------- checkpoints
    def get_state(self) -> dict:
        d = dict(hits=self.hits, region_hits=self.region_hits, map_hits=self.map_hits,
                 nozzle_counts=self.nozzle_counts, casts=np.int64(self.casts),
                 nozzle_positions=np.array([nz.position for nz in self.nozzles]),
                 nozzle_directions=np.array([nz.direction for nz in self.nozzles]),
                 placed=np.array(self.placed, bool))
        d.update(self.rays_passes.state("rays_"))
        d.update(self.zone_passes.state("zone_"))
        return {k: np.array(v) for k, v in d.items()}

    def set_state(self, d: dict) -> None:
        for k in ("hits", "region_hits", "map_hits", "nozzle_counts"):
            getattr(self, k)[...] = d[k]
        self.casts = int(d["casts"])
        self.placed = [bool(p) for p in d["placed"]]
        for i, sp in enumerate(self.sprays):
            if sp.gun_to_bed is not None and self.placed[i]:
                nz = self.nozzles[i]
                dvec, along, across = _frame(d["nozzle_directions"][i], sp.fan_along)
                self.nozzles[i] = Nozzle(nz.index, np.array(d["nozzle_positions"][i]), dvec, along, across,
                                         nz.pattern, nz.tan_half, nz.distribution, nz.sigma_rad, nz.profile,
                                         nz.solids_rate, nz.start, nz.stop)
        self.rays_passes.set_state("rays_", d)
        self.zone_passes.set_state("zone_", d)

    # ----------------------------------------------------------------- explain
    def explain(self) -> str:
        lines = []
        for i, nz in enumerate(self.nozzles):
            sp = self.sprays[i]
            half = sp.half_angles
            where = (f"at ({', '.join(f'{1e3 * v:.4g}' for v in nz.position)}) mm aiming "
                     f"({', '.join(f'{v:.3g}' for v in nz.direction)})" if sp.gun_to_bed is None else
                     f"{sp.gun_to_bed * 1e3:.4g} mm above the fitted bed surface at its start, y = "
                     f"{sp.axial_position * 1e3:.4g} mm")
            start = sp.start if isinstance(sp.start, str) else "set"
            lines.append(f"    gun {i}: {where}; {sp.pattern} {half[0]:g} x {half[1]:g} deg, {sp.distribution}; "
                         f"{sp.rate * 6e4:.4g} g/min at {sp.solids_fraction:.3g} solids; from t = {nz.start:.4g} s "
                         f"({start}) to {min(nz.stop, self.total):.4g} s; {self.rays[i]} rays per cast")
        lines.append(f"    every {self.cast_every} steps = {self.interval * 1e3:.4g} ms ({self.interval_reason}); "
                     f"rays per cast of the smallest gun: {min(self.rays)} ({self.rays_reason}); "
                     f"each ray carries {self.ray_mass:.4g} kg of solids; {self.layout.n_bins} map bins per particle")
        return "\n".join(lines)
