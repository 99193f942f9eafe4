"""Body-frame coating map: equal-area bins aligned to the shape's features.

A layout is ``rows`` x ``sectors`` bins.  A row is a band of one feature (region 0 upper
cap, 1 lower cap, 2 band; spheres all 0; capsules 0 upper hemisphere, 1 lower
hemisphere, 2 cylinder) between two values of its row coordinate; a sector is an
azimuth interval of width 2 pi / sectors, phi = atan2(y, x) in [0, 2 pi).  Rows never
straddle a feature edge, so the cap ring that touches the rim (the cap-band edge, where
thin coat and chipping show up) is a row of its own.

Equal areas.  Every curved feature here is a zone of a sphere or a cylinder, whose area
is 2 pi R dz (Archimedes' hat-box theorem: a spherical zone of height dz has the area
of the circumscribed cylinder's), so rows equal in body z are equal in area:
cap of a bi-convex tablet 2 pi R2 h (h its height, rows in z from the rim to the apex),
band 2 pi R1 L1, sphere 4 pi r^2, capsule hemispheres 2 pi r^2 and cylinder 4 pi r l.
Flat caps are discs, split at rho_k = r sqrt(k / n) (equal areas pi r^2 / n).  Within a
feature all bins have one area; the rows per feature are chosen so that the bins of all
features have about the same area (``bins`` of them in total, about).

Row order, for drawing the map from the top pole down: upper cap (apex to rim), band
(top to bottom), lower cap (rim to apex); capsules likewise, spheres top to bottom.
Bin index = row * sectors + sector.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: row coordinate codes (``row_coordinate`` attr): body z [m], or the cylindrical
#: radius rho = sqrt(x^2 + y^2) [m] (flat tablet faces)
COORD_Z = 0
COORD_RHO = 1

#: largest ratio of row areas between features that layout_for accepts before it
#: departs further from the requested number of bins
EQUAL_ENOUGH = 1.5

COORDINATES = ("row coordinate lo/hi[:, 0]: body z [m] (row_coordinate 0) or, on the flat "
               "faces of a flat tablet, rho = sqrt(x^2 + y^2) [m] (row_coordinate 1); "
               "column lo/hi[:, 1]: azimuth phi = atan2(y, x) in [0, 2 pi) [rad]; body frame, "
               "symmetry axis z; bin = row * sectors + sector")


def _geometry(geometry):
    """A multi-sphere tablet's map is its exact tablet's."""
    return geometry.tablet if getattr(geometry, "name", None) == "multisphere" else geometry


def surface_area(geometry) -> float:
    """Surface area [m^2] of a ParticleShape (the sum of its features' areas)."""
    return float(sum(a for _, a in _features(_geometry(geometry))))


def _features(g):
    """(region, area) of each feature of shape g, in top-down row order."""
    if g.name == "tablet":
        r, a, R1 = g.rim_radius, 0.5 * g.edge_thickness, g.band_radius
        cap = math.pi * r * r if g.is_flat else 2.0 * math.pi * g.cap_radius * g.cap_height
        return [(0, cap), (2, 2.0 * math.pi * R1 * 2.0 * a), (1, cap)]
    if g.name == "sphere":
        return [(0, 4.0 * math.pi * g.radius ** 2)]
    if g.name == "capsule":
        r, l = g.radius, g.half_segment
        return [(0, 2.0 * math.pi * r * r), (2, 2.0 * math.pi * r * 2.0 * l), (1, 2.0 * math.pi * r * r)]
    raise ValueError(f"no coating map for shape {g.name!r}")


def _feature_rows(g, region: int, n: int):
    """(coordinate code, row edges lo -> hi in top-down order) of feature ``region``."""
    if g.name == "tablet":
        a = 0.5 * g.edge_thickness
        if region == 2:
            return COORD_Z, np.linspace(a, -a, n + 1)
        sign = 1.0 if region == 0 else -1.0
        if g.is_flat:
            rho = g.rim_radius * np.sqrt(np.arange(n + 1) / n)       # equal-area rings
            return COORD_RHO, (rho if region == 0 else rho[::-1])
        c = 0.5 * g.center_thickness
        z = np.linspace(c, a, n + 1)                                 # apex -> rim, equal in z
        return COORD_Z, (z if region == 0 else -z[::-1])
    if g.name == "sphere":
        return COORD_Z, np.linspace(g.radius, -g.radius, n + 1)
    r, l = g.radius, g.half_segment
    if region == 2:
        return COORD_Z, np.linspace(l, -l, n + 1)
    z = np.linspace(l + r, l, n + 1)
    return COORD_Z, (z if region == 0 else -z[::-1])


@dataclass(frozen=True, eq=False)
class BinLayout:
    """Equal-area bins of a particle's surface, body frame (module notes).

    Attributes
    ----------
    sectors : int
        Azimuthal sectors per row.
    row_feature : (R,) int
        Region of each row.
    row_coordinate : (R,) int
        COORD_Z or COORD_RHO.
    row_lo, row_hi : (R,) float [m]
        Row bounds, in top-down order (``row_lo`` is the top/inner edge; for z rows
        row_lo > row_hi).
    row_area : (R,) float [m^2]
    row_centre : (R, 2) float [m]
        (rho, z) of each row's mid-area circle on the surface.
    shape : str
        Name of the shape the layout was made for.
    """

    sectors: int
    row_feature: np.ndarray
    row_coordinate: np.ndarray
    row_lo: np.ndarray
    row_hi: np.ndarray
    row_area: np.ndarray
    row_centre: np.ndarray
    shape: str = ""

    # -- sizes -------------------------------------------------------------------------
    @property
    def rows(self) -> int:
        return len(self.row_feature)

    @property
    def n_bins(self) -> int:
        return self.rows * self.sectors

    @property
    def feature(self) -> np.ndarray:
        """(B,) region of each bin."""
        return np.repeat(self.row_feature, self.sectors)

    @property
    def area(self) -> np.ndarray:
        """(B,) area of each bin [m^2]; sums to the shape's surface area."""
        return np.repeat(self.row_area / self.sectors, self.sectors)

    @property
    def row(self) -> np.ndarray:
        """(B,) row of each bin."""
        return np.repeat(np.arange(self.rows), self.sectors)

    @property
    def sector(self) -> np.ndarray:
        """(B,) sector of each bin."""
        return np.tile(np.arange(self.sectors), self.rows)

    def _phi_edges(self):
        return 2.0 * math.pi * np.arange(self.sectors + 1) / self.sectors

    @property
    def lo(self) -> np.ndarray:
        """(B, 2) lower bounds: (row coordinate at the row's top/inner edge, phi)."""
        e = self._phi_edges()
        return np.column_stack([np.repeat(self.row_lo, self.sectors), np.tile(e[:-1], self.rows)])

    @property
    def hi(self) -> np.ndarray:
        """(B, 2) upper bounds: (row coordinate at the row's bottom/outer edge, phi)."""
        e = self._phi_edges()
        return np.column_stack([np.repeat(self.row_hi, self.sectors), np.tile(e[1:], self.rows)])

    @property
    def centre(self) -> np.ndarray:
        """(B, 3) a point on the surface at the middle of each bin (body frame) [m]:
        the row's mid-area circle at the sector's mid azimuth."""
        phi = 2.0 * math.pi * (np.arange(self.sectors) + 0.5) / self.sectors
        rho = np.repeat(self.row_centre[:, 0], self.sectors)
        z = np.repeat(self.row_centre[:, 1], self.sectors)
        p = np.tile(phi, self.rows)
        return np.column_stack([rho * np.cos(p), rho * np.sin(p), z])

    # -- binning -----------------------------------------------------------------------
    def bin_of(self, body_point, region) -> np.ndarray:
        """Bin of each body-frame surface point.

        Parameters
        ----------
        body_point : (K, 3) float [m]
            Points on the surface, body frame (RayTracer.trace's ``body_point``).
        region : (K,) int
            Their regions (RayTracer.trace's ``region``).  A region without rows (the band
            of a lens) falls to the cap on the point's side.

        Returns
        -------
        (K,) int64
            Bin index; points just outside their row range (round-off at a feature edge)
            go to the nearest row of their feature.
        """
        p = np.asarray(body_point, dtype=float).reshape(-1, 3)
        reg = np.asarray(region).reshape(-1).astype(np.int64)
        phi = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2.0 * math.pi)
        sector = np.minimum((phi * (self.sectors / (2.0 * math.pi))).astype(np.int64), self.sectors - 1)
        present = np.unique(self.row_feature)
        if not np.all(np.isin(reg, present)):
            side = np.where(p[:, 2] >= 0.0, 0, 1)
            side = np.where(np.isin(side, present), side, present[0])
            reg = np.where(np.isin(reg, present), reg, side)
        row = np.zeros(len(p), dtype=np.int64)
        for f in present:
            sel = reg == f
            if not np.any(sel):
                continue
            rows = np.flatnonzero(self.row_feature == f)
            coord = self.row_coordinate[rows[0]]
            c = p[sel, 2] if coord == COORD_Z else np.hypot(p[sel, 0], p[sel, 1])
            # the feature's edges ascending, and the row of each interval between them
            edges = np.concatenate([self.row_lo[rows], self.row_hi[rows[-1:]]])
            if edges[0] > edges[-1]:
                edges, order = edges[::-1], rows[::-1]
            else:
                order = rows
            i = np.clip(np.searchsorted(edges, c, side="right") - 1, 0, len(rows) - 1)
            row[sel] = order[i]
        return row * self.sectors + sector

    # -- output ------------------------------------------------------------------------
    def attrs(self) -> dict:
        """The layout as HDF5 attributes of ``/coating/map`` (spray-spec: feature, area,
        lo, hi, coordinates, sectors, rows; and row_coordinate, centre, shape)."""
        return {"feature": self.feature.astype(np.int8), "area": self.area,
                "lo": self.lo, "hi": self.hi, "coordinates": COORDINATES,
                "sectors": int(self.sectors), "rows": int(self.rows),
                "row_coordinate": np.repeat(self.row_coordinate, self.sectors).astype(np.int8),
                "centre": self.centre, "shape": self.shape}

    @classmethod
    def from_attrs(cls, attrs) -> "BinLayout":
        """The layout back from :meth:`attrs` (e.g. ``h5["/coating/map"].attrs``)."""
        S = int(attrs["sectors"])
        take = lambda k: np.asarray(attrs[k])[::S]
        lo, hi = np.asarray(attrs["lo"]), np.asarray(attrs["hi"])
        centre = np.asarray(attrs["centre"])[::S]
        shape = attrs.get("shape", "") if hasattr(attrs, "get") else ""
        if isinstance(shape, bytes):
            shape = shape.decode()
        return cls(S, take("feature").astype(np.int64), take("row_coordinate").astype(np.int64),
                   lo[::S, 0].copy(), hi[::S, 0].copy(), take("area") * S,
                   np.column_stack([np.hypot(centre[:, 0], centre[:, 1]), centre[:, 2]]), str(shape))


def layout_for(geometry, sectors: int = 8, bins: int = 48) -> BinLayout:
    """The equal-area bin layout of a particle shape.

    Parameters
    ----------
    geometry : core/shapes.py ParticleShape
        SphereGeometry, TabletGeometry, CapsuleGeometry (a multi-sphere tablet maps as its
        tablet).
    sectors : int
        Azimuthal sectors (scene ``[coating] map_sectors``).
    bins : int
        About how many bins in all: about bins / sectors rows (up to twice that when a
        feature is much larger than the others), shared so that the rows of all
        features have areas within a factor EQUAL_ENOUGH (the two caps alike).  Each tablet cap gets at least 2 rows (so that the rim ring is not the
        whole cap), any other feature of nonzero area at least 1; a feature of zero
        area (the band of a lens, the cylinder of a capsule with length = diameter)
        gets none.

    Returns
    -------
    BinLayout
    """
    if int(sectors) < 1:
        raise ValueError(f"sectors = {sectors!r}: must be >= 1")
    g = _geometry(geometry)
    feats = [(region, area) for region, area in _features(g) if area > 0.0]
    counts = _row_counts(g, feats, max(1, int(math.floor(bins / sectors + 0.5))))
    r_feat, r_coord, r_lo, r_hi, r_area, r_centre = [], [], [], [], [], []
    for (region, area), n in zip(feats, counts):
        coord, edges = _feature_rows(g, region, n)
        for k in range(n):
            lo, hi = float(edges[k]), float(edges[k + 1])
            r_feat.append(region); r_coord.append(coord); r_lo.append(lo); r_hi.append(hi)
            r_area.append(area / n)
            r_centre.append(_row_centre(g, region, coord, lo, hi))
    return BinLayout(int(sectors), np.array(r_feat, dtype=np.int64), np.array(r_coord, dtype=np.int64),
                     np.array(r_lo), np.array(r_hi), np.array(r_area), np.array(r_centre), g.name)


def _row_counts(g, feats, target):
    """Rows per feature: the two caps (or hemispheres) get the same number, each feature
    at least one (each tablet cap two), at most 2 target rows in all; of the choices
    whose row areas differ by at most the factor EQUAL_ENOUGH, the one nearest
    ``target`` rows (then the most even); if none, the most even."""
    regions = [r for r, _ in feats]
    area = dict(feats)
    if len(feats) == 1:
        return [max(target, 2 if g.name == "sphere" else 1)]
    if 2 not in area:                       # two caps, no band (a lens, a ball capsule)
        n = max(1 if g.name != "tablet" else 2, int(math.floor(target / 2 + 0.5)))
        return [n, n]
    least_cap = 2 if g.name == "tablet" else 1
    best = None
    for n_cap in range(least_cap, 2 * target + 1):
        for n_mid in range(1, 2 * target + 1):
            total = 2 * n_cap + n_mid
            if total > max(2 * target, 2 * least_cap + 1):
                continue
            per_row = (area[0] / n_cap, area[2] / n_mid)
            ratio = max(per_row) / min(per_row)
            even = ratio <= EQUAL_ENOUGH
            key = (not even, abs(total - target) if even else 0, ratio, total)
            if best is None or key < best[0]:
                best = (key, n_cap, n_mid)
    _, n_cap, n_mid = best
    return [n_mid if r == 2 else n_cap for r in regions]


def _row_centre(g, region, coord, lo, hi):
    """(rho, z) of the circle that halves the row's area."""
    if coord == COORD_RHO:
        z = 0.5 * g.edge_thickness * (1.0 if region == 0 else -1.0)
        return math.sqrt(0.5 * (lo * lo + hi * hi)), z
    z = 0.5 * (lo + hi)                                  # area is linear in z
    if g.name == "tablet":
        if region == 2:
            R, zc = g.band_radius, 0.0
        else:
            R, zc = g.cap_radius, (-g.cap_offset if region == 0 else g.cap_offset)
    elif g.name == "sphere":
        R, zc = g.radius, 0.0
    else:
        if region == 2:
            return g.radius, z
        R, zc = g.radius, (g.half_segment if region == 0 else -g.half_segment)
    return math.sqrt(max(R * R - (z - zc) ** 2, 0.0)), z
