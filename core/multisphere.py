"""Multi-sphere tablets: N identical spheres that fill the exact bi-convex tablet (the
representations of Fig. 4.17, N = 10, 26, 66, 178), for comparing shape fidelity against
run time.  A scene runs them with ``[particles] shape = "multisphere"`` and ``spheres =
N``: the engine (core/_engine.pyx, SHAPE_CLUMP) takes the member centres and radius
placed here as a rigid clump per body.

The dissertation says only that "the number, the diameter of the spheres, and the
locations of these spheres were determined to give the best representation of the
geometry of the tablet" (Sec. 4.4).  The placement here, for a given N:

1. Spheres of radius r lie in layers 2r apart along the tablet axis, symmetric about
   the mid-plane (either a layer at z = 0, or two at z = +-r).
2. In each layer the allowed disc is where a sphere stays inside the tablet: its
   centre at least r from every bounding surface.  The tablet is the intersection of
   the band sphere and two cap spheres (or planes, for flat faces), so the distance
   to its surface from inside is the smallest of the distances to each one.
3. The disc is filled with concentric rings: the outermost on the disc's edge (so the
   members reach the tablet's surface, where contacts happen), then inwards every 2r,
   and a centre sphere when the last ring would be smaller than 1.155 r.  A ring of
   radius rho holds at most floor(pi / asin(r / rho)) spheres without overlap.
4. r is the largest radius at which the rings hold at least N spheres.  The surplus is
   removed from the inside outwards, so the outer rings stay full.  A mirrored pair of
   layers always loses the same number; no ring is left with 1 or 2 spheres.

Every member lies inside the tablet, and no two overlap (rings 2r apart radially,
layers 2r apart axially, members 2r apart along a ring).  The arrangement is
mirror-symmetric about z = 0, and each ring has 3 or more equally spaced members.  So
the centre of mass is the tablet centre and the inertia tensor is diagonal with
Ixx = Iyy, like the tablet's.  Its mass and inertia are exact for the union of the
members, because they do not overlap.  A scene may instead give the clump the exact
tablet's mass and inertia (``tablet_mass_properties``), so that only the contact
geometry differs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .shapes import ParticleShape, TabletGeometry

#: the representations of Fig. 4.17
SPHERE_COUNTS = (10, 26, 66, 178)
#: smallest ring radius / r that holds 3 spheres (1 / sin 60 deg)
_MIN_RING = 1.0 / math.sin(math.pi / 3.0)


@dataclass(frozen=True)
class MultiSphere:
    """N identical member spheres in the tablet's body frame (symmetry axis z)."""

    tablet: TabletGeometry
    centres: np.ndarray          # (N, 3) [m]
    radius: float                # [m]
    layers: tuple                # z of each layer [m]

    @property
    def count(self) -> int:
        return len(self.centres)

    @property
    def volume(self) -> float:
        """Union volume = N (4/3) pi r^3: the members do not overlap [m^3]."""
        return self.count * 4.0 / 3.0 * math.pi * self.radius ** 3

    @property
    def fill_fraction(self) -> float:
        return self.volume / self.tablet.volume

    def mass(self, density: float) -> float:
        return density * self.volume

    def inertia(self, density: float) -> tuple:
        """Principal moments (Ixx, Iyy, Izz) about the centre [kg m^2]: each member's
        2/5 m r^2 plus m d^2 (parallel axes); off-diagonal terms vanish by symmetry."""
        m = density * 4.0 / 3.0 * math.pi * self.radius ** 3
        c = self.centres
        own = 0.4 * m * self.radius ** 2 * self.count
        x2, y2, z2 = (float(np.sum(c[:, k] ** 2)) for k in range(3))
        return (own + m * (y2 + z2), own + m * (x2 + z2), own + m * (x2 + y2))

    def surface_gap(self, samples: int = 4000, seed: int = 0) -> tuple:
        """(max, mean) distance from the tablet's surface to the members' surface [m]:
        how far the clump falls short of the true shape (0 where a member touches it)."""
        pts = tablet_surface_points(self.tablet, samples, seed)
        d = np.min(np.linalg.norm(pts[:, None, :] - self.centres[None, :, :], axis=2), axis=1) - self.radius
        return float(np.max(d)), float(np.mean(d))


def tablet_mass_properties(tablet: TabletGeometry, density: float) -> tuple:
    """The exact tablet's (mass, inertia), for a clump that should move like the tablet."""
    return tablet.mass(density), tablet.inertia(density)


def depth_inside(tablet: TabletGeometry, p: np.ndarray) -> np.ndarray:
    """Distance from points inside the tablet to its surface [m] (negative outside):
    the smallest distance to the band sphere and the two caps."""
    p = np.atleast_2d(p)
    d = tablet.band_radius - np.linalg.norm(p, axis=1)
    if tablet.is_flat:
        return np.minimum(d, 0.5 * tablet.edge_thickness - np.abs(p[:, 2]))
    for s in (1.0, -1.0):
        c = np.array([0.0, 0.0, -s * tablet.cap_offset])
        d = np.minimum(d, tablet.cap_radius - np.linalg.norm(p - c, axis=1))
    return d


def tablet_surface_points(tablet: TabletGeometry, n: int, seed: int = 0) -> np.ndarray:
    """Points on the tablet's surface: random directions projected out to the surface
    (bisection on the depth along each ray; the tablet is star-shaped about its centre)."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    lo = np.zeros(n)
    hi = np.full(n, tablet.bounding_radius * 1.01)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        inside = depth_inside(tablet, u * mid[:, None]) >= 0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    return u * lo[:, None]


def _disc_radius(tablet: TabletGeometry, z: float, r: float) -> float:
    """Largest rho with the point (rho, 0, z) at least r inside the tablet; -1 if none."""
    if depth_inside(tablet, np.array([0.0, 0.0, z]))[0] < r:
        return -1.0
    lo, hi = 0.0, tablet.bounding_radius
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if depth_inside(tablet, np.array([mid, 0.0, z]))[0] >= r:
            lo = mid
        else:
            hi = mid
    return lo


def _rings(rho_max: float, r: float) -> list:
    """[(ring radius, capacity)], outermost first; radius 0 = the centre sphere."""
    rings = []
    rho = rho_max
    while rho >= _MIN_RING * r - 1e-15:
        cap = int(math.floor(math.pi / math.asin(min(1.0, r / rho)) + 1e-9))
        rings.append((rho, cap))
        rho -= 2.0 * r
    if rho > -r and (not rings or rings[-1][0] >= 2.0 * r - 1e-15):
        rings.append((0.0, 1))
    return rings


def _layer_heights(tablet: TabletGeometry, r: float, middle: bool) -> list:
    half = 0.5 * tablet.center_thickness
    zs = []
    k = 0
    while True:
        z = (2.0 * k if middle else 2.0 * k + 1.0) * r
        if z > half - r + 1e-15:
            break
        zs.append(z)
        k += 1
    return zs          # z >= 0; mirrored below


def _plan(tablet: TabletGeometry, r: float, middle: bool):
    """Per layer (z >= 0): its rings [(rho, capacity)], and the total capacity."""
    plan = []
    for z in _layer_heights(tablet, r, middle):
        rho = _disc_radius(tablet, z, r)
        if rho < 0:
            continue
        plan.append((z, _rings(rho, r)))
    total = 0
    for z, rings in plan:
        k = sum(c for _, c in rings)
        total += k if z == 0.0 else 2 * k
    return plan, total


def _trim(plan, n_target: int):
    """Counts per ring reaching exactly n_target: surplus taken from the inside out
    (the centre sphere, then inner rings, middle layer first), a mirrored pair of
    layers losing the same; a ring keeps >= 3 members or none.  None if impossible."""
    counts = [[c for _, c in rings] for _, rings in plan]
    total = sum((1 if z == 0.0 else 2) * sum(cs) for (z, _), cs in zip(plan, counts))
    surplus = total - n_target
    # order: middle layer first, then layers outwards in z; within a layer, inner rings first
    order = sorted(range(len(plan)), key=lambda i: plan[i][0])
    for li in order:
        weight = 1 if plan[li][0] == 0.0 else 2
        rings = plan[li][1]
        for ri in reversed(range(len(rings))):
            while surplus >= weight and counts[li][ri] > 0:
                c = counts[li][ri]
                if rings[ri][0] == 0.0 or c > 3:
                    step = 1
                elif weight * c <= surplus:
                    step = c                  # drop the whole ring of 3
                else:
                    break
                counts[li][ri] -= step
                surplus -= weight * step
            if surplus == 0:
                return counts
    return counts if surplus == 0 else None


def place(tablet: TabletGeometry, n: int) -> MultiSphere:
    """N identical spheres filling ``tablet`` (see the module docstring).

    Raises
    ------
    ValueError
        For n < 1, or when no radius gives exactly n with the symmetry kept.
    """
    if n < 1:
        raise ValueError(f"spheres = {n}: must be >= 1")
    r_hi = 0.5 * min(tablet.center_thickness, tablet.diameter) * (1 - 1e-9)
    best = None
    for middle in (True, False):
        # the capacity falls as r grows: find the largest r that holds n (coarse scan
        # down, then bisection), then step down until the surplus can be trimmed
        grid = np.geomspace(r_hi, r_hi * 1e-3, 240)
        k = next((i for i, r in enumerate(grid) if _plan(tablet, float(r), middle)[1] >= n), None)
        if k is None:
            continue
        lo = float(grid[k])
        hi = float(grid[k - 1]) if k > 0 else lo
        for _ in range(40 if k > 0 else 0):
            mid = 0.5 * (lo + hi)
            if _plan(tablet, mid, middle)[1] >= n:
                lo = mid
            else:
                hi = mid
        r = lo
        for _ in range(400):
            plan, total = _plan(tablet, r, middle)
            counts = _trim(plan, n) if total >= n else None
            if counts is not None:
                if best is None or r > best[0]:
                    best = (r, plan, counts)
                break
            r *= 0.999
    if best is None:
        raise ValueError(f"spheres = {n}: no symmetric arrangement of exactly {n} spheres found")
    r, plan, counts = best
    centres, layers = [], []
    for (z, rings), cs in zip(plan, counts):
        for zz in ((z,) if z == 0.0 else (z, -z)):
            layers.append(zz)
            for (rho, _), c in zip(rings, cs):
                if c == 0:
                    continue
                if rho == 0.0:
                    centres.append((0.0, 0.0, zz))
                    continue
                for k in range(c):
                    a = 2.0 * math.pi * k / c
                    centres.append((rho * math.cos(a), rho * math.sin(a), zz))
    return MultiSphere(tablet, np.array(centres), r, tuple(sorted(layers)))


@dataclass(frozen=True)
class ClumpShape(ParticleShape):
    """A multi-sphere tablet as a particle shape (core/shapes.py ParticleShape): the
    tablet's bounding radius, lever arms and outline, the members' contact geometry, and
    the mass properties of ``particles.mass_properties`` ("tablet": the exact tablet's,
    so only the contact geometry differs; "members": their union's)."""

    clump: MultiSphere
    mass_properties: str = "tablet"

    name = "multisphere"
    scene_keys = ("diameter", "center_thickness", "edge_thickness", "spheres")
    has_rims = False            # members touching count as patch-patch

    @property
    def tablet(self) -> TabletGeometry:
        return self.clump.tablet

    @property
    def volume(self) -> float:
        return self.tablet.volume

    def mass(self, density: float) -> float:
        return (self.clump if self.mass_properties == "members" else self.tablet).mass(density)

    def inertia(self, density: float) -> tuple:
        return tuple((self.clump if self.mass_properties == "members" else self.tablet).inertia(density))

    @property
    def bounding_radius(self) -> float:
        return self.tablet.bounding_radius

    @property
    def guard_size(self) -> float:
        return self.tablet.guard_size

    @property
    def bridge_radius(self) -> tuple:
        return self.clump.radius, "member sphere", False

    def depth_limit(self, share: float) -> float:
        """share of the tablet's size, and at most one member radius: deeper, two members'
        centres would pass each other and the contact normal flip."""
        return min(share * self.guard_size, self.clump.radius)

    def surface_samples(self) -> tuple:
        """The exact tablet's: the members reach its surface, so its lever arms bound theirs."""
        return self.tablet.surface_samples()

    def outline(self, points_per_arc: int = 12) -> tuple:
        return self.tablet.outline(points_per_arc)

    def kernel_params(self) -> dict:
        """Member centres (body frame) and their common radius."""
        return {"members": np.asarray(self.clump.centres, float), "radius": self.clump.radius}

    @property
    def contacts_at_once(self) -> int:
        """Members of the outer layer: a flat landing puts all of them on the wall at once."""
        c = self.clump.centres
        return int(np.sum(np.abs(c[:, 2] - c[:, 2].min()) < 1e-9 * self.tablet.diameter))

    def attrs(self) -> dict:
        """The tablet's dimensions, the member count, the mass properties' source and the
        members' radius."""
        return {**self.tablet.attrs(), "spheres": self.clump.count, "mass_properties": self.mass_properties,
                "member_radius": self.clump.radius}

    def describe(self) -> str:
        return (f"{self.clump.count} spheres of r = {self.clump.radius * 1e3:.3g} mm filling the tablet "
                f"{self.tablet.describe()}; mass properties: {self.mass_properties}")
