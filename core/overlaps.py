"""Overlaps of a pose: the contacts a set of bodies starts with, their exact depths, and
the elastic energy the normal law releases from them.

A settled bed starts with every body touching its neighbours and the walls.  The
loader (core/scene.py) refuses only what the run-time overlap guard would stop at
once, an overlap deeper than :data:`OVERLAP_LIMIT` of the particle size; the guard
(core/simulation.py) counts the energy the start overlaps hold as a source.  Both ask
:func:`find` for the contacts, which runs the contact table's own kernels
(core/contact/table.py rows, through the probes of core/contact/_probe.pyx) on:

- every pair whose bounding balls overlap (a cell list, so the cost grows as N), with at
  least one body free (the engine never lists two fixed bodies);
- every free body (or clump member) within its bounding radius of a wall.

A multi-sphere tablet's contacts are its members', as in the engine.  The energy of the
normal law per contact (docs/numerics.md, "Start overlaps"):

- Walton-Braun: a fresh contact loads along k1 at its first step (delta_max = delta),
  then unloads along k2 = k1 / e^2 and leaves the surfaces at delta (1 - k1/k2); it
  releases k1^2 delta^2 / (2 k2) = e^2 k1 delta^2 / 2, whatever the path (a reload
  along k1 stores less than it took).  :func:`pancoat.core.derived.walton_braun_release`.
- Hertz: the spring holds (8/15) E* sqrt(R*) delta^(5/2); a free push-apart releases the
  share :func:`pancoat.core.derived.hertz_release_fraction` of it (the damping takes the
  rest), a slower one up to all of it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import derived

__all__ = ["OVERLAP_LIMIT", "Overlaps", "find", "close_pairs"]

#: The run-time guard stops a run when an overlap exceeds this share of the particle size
#: (ParticleShape.guard_size; a clump: at most one member radius, ClumpShape.depth_limit);
#: the loader refuses a start pose deeper than that.
OVERLAP_LIMIT = 0.10


@dataclass(frozen=True)
class Overlaps:
    """The touching contacts of one pose.

    Attributes
    ----------
    body : (K,) int
        The body of each contact.
    other : (K,) int
        Its partner body (>= 0), or ``-1 - w`` for wall ``w`` of ``walls``.
    depth : (K,) float [m]
        Overlap > 0 (a clump: of the two members, or the member and the wall).
    r_star : (K,) float [m]
        The Hertz radius R* of the contact (spheres; 0 for the other shapes).
    walls : tuple of str
        The walls' labels, in the engine's order.
    """

    body: np.ndarray
    other: np.ndarray
    depth: np.ndarray
    r_star: np.ndarray
    walls: tuple = ()

    def __len__(self) -> int:
        return len(self.depth)

    @property
    def max_depth(self) -> float:
        return float(self.depth.max()) if len(self) else 0.0

    def deepest(self) -> int:
        """Index of the deepest contact (-1 when there is none)."""
        return int(np.argmax(self.depth)) if len(self) else -1

    def names(self, k: int) -> tuple[str, str]:
        """("body[i]", "body[j]" or "the drum wall"/"the floor"/"the end wall -y") of contact k."""
        j = int(self.other[k])
        if j >= 0:
            return f"body[{int(self.body[k])}]", f"body[{j}]"
        wall = self.walls[-1 - j]
        return f"body[{int(self.body[k])}]", "the drum wall" if wall == "drum" else f"the {wall}"

    def describe(self, k: int) -> str:
        """One phrase: "body[0] and body[1] overlap by 0.6 mm"."""
        a, b = self.names(k)
        return f"{a} and {b} overlap by {self.depth[k] * 1e3:.4g} mm"

    def energy(self, normal: dict, *, free_release: bool = False) -> float:
        """Elastic energy [J] the normal law can release from these overlaps.

        Parameters
        ----------
        normal : dict
            The engine's normal law (``model`` "walton-braun" with k1, k2, or "hertz"
            with e_star, beta).
        free_release : bool
            Hertz: what a free push-apart releases (the damping's share taken out)
            rather than the whole spring energy, which bounds any release.
            Walton-Braun releases the same on any path.
        """
        if not len(self):
            return 0.0
        if normal["model"] == "hertz":
            e = derived.hertz_spring_energy(normal["e_star"], self.r_star, self.depth)
            share = derived.hertz_release_fraction(normal["beta"]) if free_release else 1.0
            return float(np.sum(e)) * share
        return float(np.sum(derived.walton_braun_release(normal["k1"], normal["k2"], self.depth)))


# ------------------------------------------------------------------- the search
def close_pairs(x: np.ndarray, cutoff: float, group: np.ndarray | None = None):
    """All pairs (i < j) of points closer than ``cutoff``, from a cell list: (i, j) int
    arrays.  ``group`` (N,) leaves out pairs of one group (the members of one clump).
    Linear in N for a bounded number of points per cell."""
    x = np.asarray(x, float).reshape(-1, 3)
    n = len(x)
    empty = (np.zeros(0, np.intp), np.zeros(0, np.intp))
    if n < 2 or not cutoff > 0.0:
        return empty
    lo = x.min(axis=0)
    span = x.max(axis=0) - lo
    cell = float(cutoff)
    while float(np.prod(np.floor(span / cell) + 3.0)) > 2.0 ** 62:   # a sparse scene: coarser cells
        cell *= 2.0
    c = np.floor((x - lo) / cell).astype(np.int64) + 1          # a border of empty cells
    dims = c.max(axis=0) + 2
    key = (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    out_i, out_j = [], []
    c2 = cutoff * cutoff
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if (dx, dy, dz) < (0, 0, 0):
                    continue                                     # each cell pair once
                nkey = key + (dx * dims[1] + dy) * dims[2] + dz
                a = np.searchsorted(skey, nkey, "left")
                b = np.searchsorted(skey, nkey, "right")
                cnt = b - a
                tot = int(cnt.sum())
                if tot == 0:
                    continue
                i = np.repeat(np.arange(n), cnt)
                start = np.repeat(a - (np.cumsum(cnt) - cnt), cnt)
                j = order[np.arange(tot) + start]
                keep = (i < j) if (dx, dy, dz) == (0, 0, 0) else (i != j)
                if group is not None:
                    keep &= group[i] != group[j]
                i, j = i[keep], j[keep]
                d = x[j] - x[i]
                near = np.einsum("ij,ij->i", d, d) < c2
                i, j = i[near], j[near]
                out_i.append(np.minimum(i, j))
                out_j.append(np.maximum(i, j))
    if not out_i:
        return empty
    return np.concatenate(out_i), np.concatenate(out_j)


def _rotations(q: np.ndarray) -> np.ndarray:
    from .contact import _probe
    return _probe.quat_to_matrix(q).reshape(-1, 3, 3)


def _pair_depth(name: str, params: dict, xa, qa, xb, qb) -> np.ndarray:
    """Depth (0 where apart) of M pose pairs through the particle-particle kernel ``name``."""
    from .contact import _probe
    if name == "tablet_tablet":
        out = _probe.tablet_tablet(params, xa, qa, xb, qb)
    elif name == "capsule_capsule":
        out = _probe.capsule_capsule(params, xa, qa, xb, qb)
    elif name == "sphere_sphere":
        out = _probe.sphere_sphere(params["radius"], xa, params["radius"], xb)
    else:                                           # a new table row needs its probe here
        raise ValueError(f"no probe for the particle-particle kernel {name!r}")
    return np.where(out["hit"], np.maximum(out["depth"], 0.0), 0.0)


def _wall_depth(name: str, params: dict, x, q, wall, drum_radius: float) -> np.ndarray:
    """Depth (0 where apart) of M poses against ``wall`` through its kernel ``name``."""
    from .contact import _probe
    if name == "tablet_plane":
        out = _probe.tablet_plane(params, x, q, wall.point, wall.normal)
    elif name == "tablet_drum":
        out = _probe.tablet_drum(params, x, q, drum_radius)
    elif name == "capsule_plane":
        out = _probe.capsule_plane(params, x, q, wall.point, wall.normal)
    elif name == "capsule_drum":
        out = _probe.capsule_drum(params, x, q, drum_radius)
    elif name == "sphere_plane":
        out = _probe.sphere_plane(params["radius"], x, wall.point, wall.normal)
    elif name == "sphere_drum":
        out = _probe.sphere_drum(params["radius"], x, drum_radius)
    else:
        raise ValueError(f"no probe for the wall kernel {name!r}")
    return np.where(out["hit"], np.maximum(out["depth"], 0.0), 0.0)


def _near_wall(x: np.ndarray, wall, reach: float, drum_radius: float) -> np.ndarray:
    """Whether a ball of radius ``reach`` at x may touch the wall (the engine's reject)."""
    if wall.kind == "plane":
        return (x - np.asarray(wall.point)) @ np.asarray(wall.normal) < reach
    return np.hypot(x[:, 0], x[:, 2]) > drum_radius - reach


def find(body_shape, table, position, orientation, fixed=None, drum_radius: float = 0.0) -> Overlaps:
    """The touching contacts of a pose, through the contact table's kernels.

    Parameters
    ----------
    body_shape : ParticleShape
        The shape the engine runs (``Particles.body_shape``: a clump for a multi-sphere
        tablet).
    table : ContactTable
        The scene's resolved rows (core/contact/table.py); its walls in the engine's order.
    position : (N, 3) float [m]
    orientation : (N, 4) float
        Unit quaternions (w, x, y, z), body -> world.
    fixed : (N,) bool, optional
        Fixed bodies touch no wall and no other fixed body (as in the engine).
    drum_radius : float [m]
        The drum's inner radius (for a drum wall).

    Returns
    -------
    Overlaps
    """
    x = np.ascontiguousarray(position, float).reshape(-1, 3)
    q = np.ascontiguousarray(orientation, float).reshape(-1, 4)
    n = len(x)
    fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool)
    params = body_shape.kernel_params()
    members = table.pair.on == "members"
    r_hertz = params.get("radius", 0.0) if body_shape.hertz else 0.0
    if members:
        off = np.asarray(params["members"], float)
        rm = float(params["radius"])
        mx = (x[:, None, :] + np.einsum("nij,mj->nmi", _rotations(q), off)).reshape(-1, 3)
        mbody = np.repeat(np.arange(n), len(off))
        mq = np.repeat(q, len(off), axis=0)
        sph = {"radius": rm}
        pts, owner, reach, pq = mx, mbody, rm, mq
    else:
        pts, owner, reach, pq = x, np.arange(n), body_shape.bounding_radius, q
    bodies, others, depths, rstars = [], [], [], []
    # pairs
    i, j = close_pairs(pts, 2.0 * reach, group=owner if members else None)
    bi, bj = owner[i], owner[j]
    keep = ~(fixed[bi] & fixed[bj])
    i, j, bi, bj = i[keep], j[keep], bi[keep], bj[keep]
    if len(i):
        d = (_pair_depth("sphere_sphere", sph, pts[i], pq[i], pts[j], pq[j]) if members
             else _pair_depth(table.pair.name, params, pts[i], pq[i], pts[j], pq[j]))
        hit = d > 0.0
        bodies.append(bi[hit]); others.append(bj[hit]); depths.append(d[hit])
        rstars.append(np.full(int(hit.sum()), 0.5 * r_hertz))
    # walls
    free = ~fixed[owner]
    for w, (wall, kernel) in enumerate(table.walls):
        near = np.flatnonzero(free & _near_wall(pts, wall, reach, drum_radius))
        if not len(near):
            continue
        d = _wall_depth(kernel.name, sph if members else params, pts[near], pq[near], wall, drum_radius)
        hit = d > 0.0
        bodies.append(owner[near][hit]); others.append(np.full(int(hit.sum()), -1 - w)); depths.append(d[hit])
        if r_hertz and wall.kind == "drum":
            # 1/R* = 1/r - 1/R_drum on the concave wall (the engine's drum_r_star)
            rs = 1.0 / (1.0 / r_hertz - 1.0 / drum_radius) if drum_radius > r_hertz else 0.0
        else:
            rs = r_hertz
        rstars.append(np.full(int(hit.sum()), rs))
    return Overlaps(_joined(bodies, np.intp), _joined(others, np.intp), _joined(depths, float),
                    _joined(rstars, float), tuple(wall.label for wall, _ in table.walls))


def _joined(parts: list, dtype) -> np.ndarray:
    return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)
