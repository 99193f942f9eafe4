"""Particle shapes and their exact mass properties.

A standard round bi-convex tablet (Song 2006, Sec. 4.1; ``docs/physics.md`` §1) is the
intersection of a *band* sphere of radius R1 centred at the tablet centre and two *cap*
spheres of radius R2.  It is described by three lengths, all in metres:

``edge_thickness`` (L1)
    height of the cylindrical-looking band at the rim; 0 for a lens.
``center_thickness`` (L2)
    overall thickness on the axis; equal to L1 for a flat-faced tablet.
``diameter`` (L3)
    rim diameter.

Derived quantities::

    R1 = sqrt((L3/2)^2 + (L1/2)^2)           alpha = atan(L1/L3)
    h  = (L2 - L1)/2                         R2 = ((L3/2)^2 + h^2) / (2 h)
    Z  = R2 - L2/2                           sin(beta) = L3 / (2 R2)

Body frame: the symmetry axis is body z.  The top cap surface belongs to the sphere
centred at (0, 0, -Z), the bottom cap to the sphere at (0, 0, +Z); the rims are circles
of radius L3/2 at z = +-L1/2.

Mass properties are exact closed forms of the solid of revolution with radius r(z)::

    V    = pi  * int r^2 dz
    I_zz = rho * int pi r^4 / 2 dz
    I_xx = I_yy = rho * int (pi r^4 / 4 + pi r^2 z^2) dz

evaluated piecewise: the band |z| <= L1/2 with r^2 = R1^2 - z^2 and each cap with
r^2 = R2^2 - (z +- Z)^2.  The caps are integrated in the depth t below the apex
(r^2 = 2 R2 t - t^2, 0 <= t <= h), which needs only the product 2 R2 h = (L3/2)^2 + h^2
and so stays exact for nearly flat faces and for the flat limit.  The dissertation's
Eq. 4.9 for the transverse inertia is misprinted and is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ShapeError",
    "ParticleShape",
    "TabletGeometry",
    "SphereGeometry",
    "CapsuleGeometry",
    "SHAPES",
    "validate_tablet",
    "validate_sphere",
    "validate_capsule",
    "equal_volume_sphere_diameter",
    "lever_terms",
    "revolved_surface",
    "GLYPH_AROUND",
]


def _mm(value: float) -> str:
    """Format a length in metres as millimetres for messages."""
    return f"{value * 1e3:.6g} mm"


class ShapeError(ValueError):
    """An invalid particle shape.

    Parameters
    ----------
    field : str
        The offending field, with the caller's prefix (e.g. ``"particles.diameter"``).
    value : float
        Its value [m].
    reason : str
        What is allowed, in millimetres.

    Notes
    -----
    ``str(err)`` is one line, e.g.
    ``particles.edge_thickness = 6 mm must be less than particles.diameter = 5 mm``.
    """

    def __init__(self, field: str, value, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            shown = _mm(value)
        else:
            shown = repr(value)
        super().__init__(f"{field} = {shown} {reason}")


def _check_length(name: str, value, *, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ShapeError(name, value, "must be a number (a length in metres)")
    value = float(value)
    if not math.isfinite(value):
        raise ShapeError(name, value, "must be finite")
    if value < 0 or (value == 0 and not allow_zero):
        raise ShapeError(name, value, "must be >= 0 mm" if allow_zero else "must be > 0 mm")
    return value


def validate_tablet(edge_thickness, center_thickness, diameter, *, prefix: str = "particles."):
    """Check that three lengths describe a convex bi-convex tablet.

    This is the one place the tablet shape rules live; the scene loader calls it.

    Parameters
    ----------
    edge_thickness : float [m]
        L1, >= 0 (0 gives a lens).
    center_thickness : float [m]
        L2, > 0 and >= L1.
    diameter : float [m]
        L3, > 0 and > L1.
    prefix : str, optional
        Prepended to the field names in error messages (``"particles."``).

    Returns
    -------
    tuple of float
        ``(edge_thickness, center_thickness, diameter)`` as floats.

    Raises
    ------
    ShapeError
        If a dimension is <= 0 (edge thickness 0 is allowed), if
        ``edge_thickness > center_thickness``, ``edge_thickness >= diameter``, or if the
        caps are so domed that the tablet is not convex.  The last case is
        ``center_thickness > sqrt(diameter^2 + edge_thickness^2) = 2 R1``, equivalent to
        R2 < L2/2 (Z < 0).  For caps no deeper than a hemisphere it is exactly R2 < R1
        (beta > 90 deg - alpha); it also refuses caps deeper than a hemisphere, whose
        rim would likewise be a re-entrant crease.
    """
    f_edge, f_center, f_diam = (prefix + n for n in ("edge_thickness", "center_thickness", "diameter"))
    L1 = _check_length(f_edge, edge_thickness, allow_zero=True)
    L2 = _check_length(f_center, center_thickness)
    L3 = _check_length(f_diam, diameter)
    if L1 > L2:
        raise ShapeError(f_edge, L1, f"must be at most {f_center} = {_mm(L2)}")
    if L1 >= L3:
        raise ShapeError(f_edge, L1, f"must be less than {f_diam} = {_mm(L3)}")
    max_center = math.hypot(L3, L1)  # 2 R1: then R2 = R1 = L2/2 and the tablet is a sphere
    if L2 > max_center * (1.0 + 1e-12):
        raise ShapeError(
            f_center,
            L2,
            f"is too domed for {f_diam} = {_mm(L3)} and {f_edge} = {_mm(L1)}: must be at most "
            f"sqrt(diameter^2 + edge_thickness^2) = {_mm(max_center)} (beyond it the cap radius "
            f"is below the band radius and the rim is a re-entrant crease: not convex)",
        )
    return L1, L2, L3


def validate_sphere(diameter, *, prefix: str = "particles."):
    """Check a sphere diameter (> 0, finite) and return it as a float [m]."""
    return _check_length(prefix + "diameter", diameter)


def validate_capsule(diameter, length, *, prefix: str = "particles."):
    """Check a capsule's diameter and overall length (cap to cap, >= diameter).

    Returns
    -------
    tuple of float
        ``(diameter, length)`` [m].
    """
    d = _check_length(prefix + "diameter", diameter)
    L = _check_length(prefix + "length", length)
    if L < d:
        raise ShapeError(prefix + "length", L, f"must be at least {prefix}diameter = {_mm(d)} "
                         "(the overall length, cap to cap; equal to the diameter is a sphere)")
    return d, L


class ParticleShape:
    """What every particle shape supplies, in one place (docs/architecture.md).

    The engine, the stability check, the scene checks, the writers and the GUI ask the
    shape; none of them tests which shape it is.  Subclasses are frozen dataclasses of
    the scene's lengths and provide:

    ``name``
        the ``particles.shape`` value; the contact table (core/contact/table.py) is keyed
        by it.
    ``scene_keys``, ``check(*values, prefix)``
        the ``[particles]`` length keys the shape takes (all required), and the check of
        their values the scene loader calls (a ShapeError names the key).
    ``volume``, ``mass(density)``, ``inertia(density)``
        exact mass properties, principal moments in the body frame (symmetry axis z).
    ``bounding_radius``
        the smallest centred ball holding the shape: the broad phase and the guard use it.
    ``guard_size``
        the length the overlap guard's limit is a share of (the smallest dimension).
    ``surface_samples()``
        surface points and unit normals (body frame) covering every kind of surface
        point, from which :func:`lever_terms` bounds the lever arm for the stability check.
    ``bridge_radius``
        ``(radius, feature, flat)``: the largest local radius of curvature of a feature
        that a liquid bridge can wet (the stiffest dashpot); ``flat`` for a flat face,
        whose radius is then the face's own.
    ``outline(points_per_arc)``
        the half-profile ``(r, z)`` revolved about body z for drawing (the render glyph
        and the form's sketch).
    ``kernel_params()``
        the numbers of the shape's kernel struct.
    ``attrs()``, ``describe()``, ``glyph()``, ``depth_limit(share)``
        its scene keys for the HDF5 file, one line for --explain, the GUI's glyph, and
        the overlap guard's limit (defaults below).
    ``isotropic``
        isotropic inertia: the engine steps the spin in the world frame.
    ``oriented``
        a random fill draws random orientations (False: orientation does not matter).
    ``has_rims``
        contacts can involve a rim (the rim-patch and rim-rim count columns apply).
    ``hertz``
        the Hertz normal law may be chosen (it is written for one sphere per body).
    """

    name = ""
    scene_keys: tuple = ()
    hertz = False           # the Hertz law (its damping and dt rule) is written for it
    isotropic = False
    oriented = True
    has_rims = False

    def mass(self, density: float) -> float:
        """Mass [kg] for a density [kg/m^3]."""
        return density * self.volume

    @property
    def equivalent_diameter(self) -> float:
        """Diameter of the sphere of equal volume [m]: the analysis' length scale."""
        return (6.0 * self.volume / math.pi) ** (1.0 / 3.0)

    def glyph(self, points_per_arc: int = 6) -> dict:
        """How the GUI draws it: ``{"kind": "profile", "outline": (r, z)}`` (revolved
        about body z) or ``{"kind": "sphere", "radius": r}``."""
        return {"kind": "profile", "outline": tuple(map(tuple, self.outline(points_per_arc)))}

    #: contacts a landing can make at once on one wall (the stability check puts their
    #: springs in parallel); a convex body touches at one point
    contacts_at_once = 1

    def attrs(self) -> dict:
        """The shape's scene keys and values, as the HDF5 file's /particles attributes."""
        return {k: getattr(self, k) for k in self.scene_keys}

    def depth_limit(self, share: float) -> float:
        """The overlap guard's limit [m]: ``share`` of guard_size."""
        return share * self.guard_size

    def describe(self) -> str:
        """One line of the shape's dimensions, in mm."""
        return ", ".join(f"{k.replace('_', ' ')} {getattr(self, k) * 1e3:.4g} mm" for k in self.scene_keys)


def lever_terms(shape: ParticleShape, inertia) -> tuple[float, float]:
    """(w_n, w_t): the largest (r x n)^T I^-1 (r x n) over the shape's surface normals n,
    and the largest (r x t)^T I^-1 (r x t) over its tangents t [1/kg] (docs/numerics.md).

    Taken over ``shape.surface_samples()``: a sphere's normal passes through its centre
    (w_n = 0, w_t = r^2 / I); a tablet's rim and a capsule's ends do not."""
    inv_i = 1.0 / np.asarray(inertia, float)
    pts, nrm = shape.surface_samples()
    rxn = np.cross(pts, nrm)
    w_n = float(np.max(np.sum(rxn * rxn * inv_i, axis=1)))
    # two orthonormal tangents per normal; the worst tangent is the top eigenvalue of the
    # 2x2 form in that plane
    helper = np.where(np.abs(nrm[:, 1:2]) < 0.9, np.array([[0.0, 1.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    t1 = np.cross(nrm, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(nrm, t1)
    a, b = np.cross(pts, t1), np.cross(pts, t2)
    faa = np.sum(a * a * inv_i, axis=1)
    fbb = np.sum(b * b * inv_i, axis=1)
    fab = np.sum(a * b * inv_i, axis=1)
    top = 0.5 * (faa + fbb) + np.sqrt(0.25 * (faa - fbb) ** 2 + fab ** 2)
    return max(w_n, 0.0), float(np.max(top))


@dataclass(frozen=True)
class TabletGeometry(ParticleShape):
    """A standard round bi-convex tablet (band sphere cut by two cap spheres).

    Parameters
    ----------
    edge_thickness : float [m]
        L1 (0 for a lens).
    center_thickness : float [m]
        L2 (equal to L1 for flat faces).
    diameter : float [m]
        L3.

    Notes
    -----
    Body frame: symmetry axis z; the identity orientation lies flat.  Validated on
    construction with :func:`validate_tablet` (field names without prefix).
    """

    edge_thickness: float
    center_thickness: float
    diameter: float

    name = "tablet"
    scene_keys = ("diameter", "center_thickness", "edge_thickness")

    @staticmethod
    def check(diameter, center_thickness, edge_thickness, *, prefix="particles."):
        """The scene loader's check of the keys (:func:`validate_tablet`)."""
        return validate_tablet(edge_thickness, center_thickness, diameter, prefix=prefix)
    has_rims = True

    def __post_init__(self):
        L1, L2, L3 = validate_tablet(self.edge_thickness, self.center_thickness, self.diameter, prefix="")
        object.__setattr__(self, "edge_thickness", L1)
        object.__setattr__(self, "center_thickness", L2)
        object.__setattr__(self, "diameter", L3)

    # -- dimensions -----------------------------------------------------------------
    @property
    def is_flat(self) -> bool:
        """True for flat faces (L2 == L1): the caps are the planes z = +-L1/2."""
        return self.center_thickness == self.edge_thickness

    @property
    def rim_radius(self) -> float:
        """L3/2 [m]."""
        return 0.5 * self.diameter

    @property
    def cap_height(self) -> float:
        """Dome height h = (L2 - L1)/2 [m]; 0 when flat."""
        return 0.5 * (self.center_thickness - self.edge_thickness)

    @property
    def band_radius(self) -> float:
        """R1 = sqrt((L3/2)^2 + (L1/2)^2) [m]."""
        return math.hypot(0.5 * self.diameter, 0.5 * self.edge_thickness)

    @property
    def cap_radius(self) -> float:
        """R2 = ((L3/2)^2 + h^2) / (2 h) [m]; ``math.inf`` when flat."""
        h = self.cap_height
        if self.is_flat:
            return math.inf
        return (self.rim_radius**2 + h * h) / (2.0 * h)

    @property
    def cap_offset(self) -> float:
        """Z = R2 - L2/2 [m]: the top cap sphere is centred at (0,0,-Z), the bottom at (0,0,+Z).

        ``math.inf`` when flat (the cap spheres are planes); always >= 0 for a valid tablet.
        """
        if self.is_flat:
            return math.inf
        return self.cap_radius - 0.5 * self.center_thickness

    @property
    def alpha(self) -> float:
        """alpha = atan(L1/L3) [rad]: the band covers directions within alpha of the equator."""
        return math.atan2(self.edge_thickness, self.diameter)

    @property
    def beta(self) -> float:
        """beta = asin(L3 / (2 R2)) [rad]: each cap covers directions within beta of +-z; 0 when flat."""
        r, h = self.rim_radius, self.cap_height
        # sin(beta) = 2 r h / (r^2 + h^2), cos(beta) = (r^2 - h^2) / (r^2 + h^2): no R2 = inf.
        return math.atan2(2.0 * r * h, r * r - h * h)

    @property
    def bounding_radius(self) -> float:
        """max(R1, L2/2) [m], the radius of the smallest centred ball holding the tablet."""
        return max(self.band_radius, 0.5 * self.center_thickness)

    # -- exact mass properties ------------------------------------------------------
    def _integrals(self):
        """Return (int r^2 dz, int r^4 dz, int r^2 z^2 dz) over the whole tablet [m^3, m^5, m^5]."""
        a = 0.5 * self.edge_thickness  # band half-height
        R1sq = self.band_radius**2
        # Band |z| <= a, r^2 = R1^2 - z^2 (even integrands: twice the [0, a] integral).
        band2 = 2.0 * (R1sq * a - a**3 / 3.0)
        band4 = 2.0 * (R1sq * R1sq * a - 2.0 * R1sq * a**3 / 3.0 + a**5 / 5.0)
        band22 = 2.0 * (R1sq * a**3 / 3.0 - a**5 / 5.0)
        # One cap, depth t below the apex z = c: z = c - t, r^2 = k t - t^2 with
        # k = 2 R2 and k h = q = r_rim^2 + h^2 (finite even when R2 = inf).
        h = self.cap_height
        c = 0.5 * self.center_thickness
        q = self.rim_radius**2 + h * h
        cap2 = q * h / 2.0 - h**3 / 3.0
        cap4 = q * q * h / 3.0 - q * h**3 / 2.0 + h**5 / 5.0
        # int_0^h (k t - t^2)(c - t)^2 dt
        cap22 = (
            q * c * c * h / 2.0
            - 2.0 * q * c * h * h / 3.0
            + q * h**3 / 4.0
            - c * c * h**3 / 3.0
            + c * h**4 / 2.0
            - h**5 / 5.0
        )
        return band2 + 2.0 * cap2, band4 + 2.0 * cap4, band22 + 2.0 * cap22

    @property
    def volume(self) -> float:
        """Exact volume [m^3] (Eq. 4.6 of the dissertation, in a cancellation-free form)."""
        return math.pi * self._integrals()[0]

    def inertia(self, density: float) -> tuple[float, float, float]:
        """Principal moments of inertia about the centre, body frame.

        Parameters
        ----------
        density : float [kg/m^3]

        Returns
        -------
        tuple of float [kg m^2]
            ``(I_xx, I_yy, I_zz)``; z is the symmetry axis so I_xx == I_yy.
        """
        _, j4, j22 = self._integrals()
        i_z = density * math.pi * j4 / 2.0
        i_x = density * math.pi * (j4 / 4.0 + j22)
        return (i_x, i_x, i_z)

    def outline(self, points_per_arc: int = 12) -> tuple[list, list]:
        """The half-profile r(z) from the bottom apex to the top apex, for drawing.

        Revolving it about body z gives the exact surface (the GUI's profile sketch and
        the VTK glyph use it).

        Parameters
        ----------
        points_per_arc : int
            Points on each cap arc and on the band arc (the rims are always included).

        Returns
        -------
        (r, z) : two lists of float [m]
            r >= 0, z increasing from -L2/2 to +L2/2; the rims are the points
            (L3/2, -+L1/2).  A flat face is the straight segment to its rim.
        """
        n = max(2, int(points_per_arc))
        a, c, h = 0.5 * self.edge_thickness, 0.5 * self.center_thickness, self.cap_height
        q = self.rim_radius**2 + h * h      # 2 R2 h, finite for flat faces too
        # top cap by depth t below its apex: r^2 = 2 R2 t - t^2 = q t / h - t^2
        cap_r, cap_z = [], []
        for i in range(n + 1):
            t = h * i / n
            cap_r.append(self.rim_radius * i / n if h == 0.0 else math.sqrt(max(q * t / h - t * t, 0.0)))
            cap_z.append(c - t)
        r1sq = self.band_radius**2
        band_z = [a - 2.0 * a * i / n for i in range(1, n)] if a > 0 else []
        band_r = [math.sqrt(r1sq - z * z) for z in band_z]
        # top apex -> top rim -> band -> bottom rim -> bottom apex, then reversed to go upward
        r = cap_r + band_r + cap_r[::-1]
        z = cap_z + band_z + [-v for v in cap_z[::-1]]
        if a == 0.0:                       # a lens: both rims are one point
            del r[n], z[n]
        return r[::-1], z[::-1]

    @property
    def guard_size(self) -> float:
        """min(L2, L3) [m]: the centred ball of that diameter fits in any orientation."""
        return min(self.center_thickness, self.diameter)

    @property
    def bridge_radius(self) -> tuple:
        """The flattest wettable feature: the caps (R2), or a flat face of radius L3/2."""
        if self.is_flat:
            return self.rim_radius, "flat face", True
        return self.cap_radius, "cap", False

    def surface_samples(self) -> tuple:
        """Band zone, caps and the rim circles with their normal cones (one meridian: the
        shape is symmetric about its axis)."""
        half1, rim = 0.5 * self.edge_thickness, self.rim_radius
        pts, nrm = [], []
        # band zone: normal through the centre (r x n = 0), only tangents matter
        for a in np.linspace(-self.alpha, self.alpha, 9):
            n = np.array([math.cos(a), 0.0, math.sin(a)])
            pts.append(self.band_radius * n)
            nrm.append(n)
        for s in np.linspace(0.0, 1.0, 33):
            for sign in (1.0, -1.0):
                if self.is_flat:
                    p = np.array([s * rim, 0.0, sign * half1])
                    n = np.array([0.0, 0.0, sign])
                else:
                    b = s * self.beta
                    n = np.array([math.sin(b), 0.0, sign * math.cos(b)])
                    p = np.array([0.0, 0.0, -sign * self.cap_offset]) + self.cap_radius * n
                pts.append(p)
                nrm.append(n)
        # rim circles: the normal cone between the band normal and the cap normal
        for sign in (1.0, -1.0):
            p = np.array([rim, 0.0, sign * half1])
            n_band = p / np.linalg.norm(p)
            n_cap = (np.array([0.0, 0.0, sign]) if self.is_flat
                     else np.array([math.sin(self.beta), 0.0, sign * math.cos(self.beta)]))
            for s in np.linspace(0.0, 1.0, 17):
                n = (1 - s) * n_band + s * n_cap
                pts.append(p)
                nrm.append(n / np.linalg.norm(n))
        return np.array(pts), np.array(nrm)

    def kernel_params(self) -> dict:
        """Values for the kernels' ``TabletShape`` struct (``core/contact/_types.pxd``).

        Returns
        -------
        dict
            Keys ``R1, R2, Z, rim_radius, half_edge, half_center, cos_beta, sin_alpha,
            bounding_radius, flat``.  For flat faces R2 = Z = 0.0, cos_beta = 1.0, flat = 1.
        """
        flat = self.is_flat
        r, h = self.rim_radius, self.cap_height
        return {
            "R1": self.band_radius,
            "R2": 0.0 if flat else self.cap_radius,
            "Z": 0.0 if flat else self.cap_offset,
            "rim_radius": r,
            "half_edge": 0.5 * self.edge_thickness,
            "half_center": 0.5 * self.center_thickness,
            "cos_beta": 1.0 if flat else (r * r - h * h) / (r * r + h * h),
            "sin_alpha": 0.5 * self.edge_thickness / self.band_radius,
            "bounding_radius": self.bounding_radius,
            "flat": 1 if flat else 0,
        }


@dataclass(frozen=True)
class SphereGeometry(ParticleShape):
    """A sphere.

    Parameters
    ----------
    diameter : float [m]
    """

    diameter: float

    name = "sphere"
    scene_keys = ("diameter",)
    check = staticmethod(validate_sphere)
    hertz = True
    isotropic = True
    oriented = False

    def __post_init__(self):
        object.__setattr__(self, "diameter", validate_sphere(self.diameter, prefix=""))

    @property
    def radius(self) -> float:
        """Radius [m]."""
        return 0.5 * self.diameter

    @property
    def volume(self) -> float:
        """Volume [m^3]."""
        return math.pi * self.diameter**3 / 6.0

    def inertia(self, density: float) -> tuple[float, float, float]:
        """``(I, I, I)`` with I = 2/5 m r^2 [kg m^2]."""
        i = 0.4 * self.mass(density) * self.radius**2
        return (i, i, i)

    @property
    def bounding_radius(self) -> float:
        """The radius [m]."""
        return self.radius

    @property
    def guard_size(self) -> float:
        return self.diameter

    @property
    def bridge_radius(self) -> tuple:
        return self.radius, "sphere", False

    def surface_samples(self) -> tuple:
        """Three points of the sphere (every normal passes through the centre)."""
        n = np.eye(3)
        return self.radius * n, n

    def outline(self, points_per_arc: int = 12) -> tuple[list, list]:
        """The half-circle from the bottom pole to the top pole."""
        n = max(2, 2 * int(points_per_arc))
        a = [math.pi * (i / n - 0.5) for i in range(n + 1)]
        return [self.radius * math.cos(t) for t in a], [self.radius * math.sin(t) for t in a]

    def glyph(self, points_per_arc: int = 6) -> dict:
        return {"kind": "sphere", "radius": self.radius}

    def kernel_params(self) -> dict:
        """The kernels take a sphere's radius."""
        return {"radius": self.radius}


@dataclass(frozen=True)
class CapsuleGeometry(ParticleShape):
    """A capsule (spherocylinder): a cylinder of the capsule's diameter closed by two
    hemispheres; axis body z.

    Parameters
    ----------
    diameter : float [m]
    length : float [m]
        Overall, cap to cap (>= diameter).

    Notes
    -----
    With r = diameter/2 and l = length/2 - r (the half-length of the axis segment), the
    cylinder has mass m_c = rho pi r^2 2l and the two hemispheres together m_s = rho
    4/3 pi r^3.  About the centre (docs/physics.md §10)::

        I_axis = m_c r^2/2 + 2/5 m_s r^2
        I_perp = m_c (r^2/4 + l^2/3) + m_s (2/5 r^2 + l^2 + 3/4 l r)

    (a hemisphere's centroid lies 3r/8 from its flat face, so each one adds
    m_s/2 [2/5 r^2 + (l + 3r/8)^2 - (3r/8)^2] by parallel axes).
    """

    diameter: float
    length: float

    name = "capsule"
    scene_keys = ("diameter", "length")
    check = staticmethod(validate_capsule)

    def __post_init__(self):
        d, L = validate_capsule(self.diameter, self.length, prefix="")
        object.__setattr__(self, "diameter", d)
        object.__setattr__(self, "length", L)

    @property
    def radius(self) -> float:
        """r = diameter/2 [m]: the cylinder's and the caps' radius."""
        return 0.5 * self.diameter

    @property
    def half_segment(self) -> float:
        """l = length/2 - r [m]: the axis segment runs from -l to +l along body z."""
        return max(0.5 * self.length - self.radius, 0.0)

    @property
    def volume(self) -> float:
        r, l = self.radius, self.half_segment
        return math.pi * r * r * (2.0 * l) + 4.0 / 3.0 * math.pi * r ** 3

    def inertia(self, density: float) -> tuple[float, float, float]:
        """``(I_perp, I_perp, I_axis)`` [kg m^2] (class notes)."""
        r, l = self.radius, self.half_segment
        m_c = density * math.pi * r * r * 2.0 * l
        m_s = density * 4.0 / 3.0 * math.pi * r ** 3
        i_axis = 0.5 * m_c * r * r + 0.4 * m_s * r * r
        i_perp = m_c * (r * r / 4.0 + l * l / 3.0) + m_s * (0.4 * r * r + l * l + 0.75 * l * r)
        return (i_perp, i_perp, i_axis)

    @property
    def bounding_radius(self) -> float:
        """length/2 [m]."""
        return 0.5 * self.length

    @property
    def guard_size(self) -> float:
        return self.diameter

    @property
    def bridge_radius(self) -> tuple:
        """The kernels give a capsule contact the radius r (its cylinder's smaller
        principal radius; the caps are spheres of radius r)."""
        return self.radius, "capsule", False

    def surface_samples(self) -> tuple:
        """The cylinder along one meridian and the two cap arcs."""
        r, l = self.radius, self.half_segment
        pts, nrm = [], []
        for z in np.linspace(-l, l, 17):
            pts.append([r, 0.0, z])
            nrm.append([1.0, 0.0, 0.0])
        for t in np.linspace(0.0, 0.5 * math.pi, 17):
            for sign in (1.0, -1.0):
                n = [math.cos(t), 0.0, sign * math.sin(t)]
                pts.append([r * n[0], 0.0, sign * l + r * n[2]])
                nrm.append(n)
        return np.array(pts), np.array(nrm)

    def outline(self, points_per_arc: int = 12) -> tuple[list, list]:
        """Bottom cap arc, the cylinder's side, top cap arc, from -length/2 to +length/2."""
        n = max(2, int(points_per_arc))
        r, l = self.radius, self.half_segment
        rs, zs = [], []
        for i in range(n + 1):                     # bottom cap: pole to the cylinder
            t = -0.5 * math.pi + 0.5 * math.pi * i / n
            rs.append(r * math.cos(t)); zs.append(-l + r * math.sin(t))
        for i in range(n + 1):                     # top cap: cylinder to the pole
            t = 0.5 * math.pi * i / n
            rs.append(r * math.cos(t)); zs.append(l + r * math.sin(t))
        if l == 0.0:
            del rs[n], zs[n]
        rs[0] = rs[-1] = 0.0
        return rs, zs

    def kernel_params(self) -> dict:
        """Values for the kernels' ``CapsuleShape`` struct (core/contact/_types.pxd)."""
        return {"radius": self.radius, "half_segment": self.half_segment,
                "bounding_radius": self.bounding_radius}


#: the particle shapes a scene can name in particles.shape, by name (multi-sphere tablets
#: are tablets represented by member spheres: core/multisphere.py ClumpShape)
SHAPES = {cls.name: cls for cls in (TabletGeometry, SphereGeometry, CapsuleGeometry)}


def equal_volume_sphere_diameter(tablet: TabletGeometry) -> float:
    """Diameter [m] of the sphere with the same volume as ``tablet``: (6 V / pi)^(1/3)."""
    return (6.0 * tablet.volume / math.pi) ** (1.0 / 3.0)


# --------------------------------------------------------------------- drawing
#: the profile turns by more than this at a crease (a tablet's rim): the surface gets two
#: normals there; smooth profiles (a capsule: 15 deg a segment at 6 points per quarter arc)
#: are shaded smooth
GLYPH_CREASE_DEG = 20.0
#: points around the axis: ~700 triangles a tablet, smooth at drum scale, cheap on software GL
GLYPH_AROUND = 20


def revolved_surface(outline, around: int = GLYPH_AROUND, crease_deg: float = GLYPH_CREASE_DEG):
    """The surface of a half-profile ``(r, z)`` revolved about z, with its normals: a
    shape's drawn surface in its body frame from its ``outline()`` (the GUI's glyph, and
    the surfaces and glyph file of ``pancoat export``).

    Each profile vertex becomes a ring of ``around`` points.  Its normal is that of the
    profile there: the mean of its two segments' outward normals, the axis at a pole
    (r = 0), and where the segments' normals differ by more than ``crease_deg`` the
    vertex is doubled, one copy with each segment's normal (a crease, not smoothed over).

    Returns
    -------
    points : (M, 3) array, normals : (M, 3) array of unit vectors, triangles : (T, 3) int array
        Triangles wind counter-clockwise seen from outside.
    """
    r = np.asarray(outline[0], float)
    z = np.asarray(outline[1], float)
    seg = np.c_[np.diff(r), np.diff(z)]
    seg_n = np.c_[seg[:, 1], -seg[:, 0]]                # outward: (dz, -dr) walking up the profile
    seg_n /= np.linalg.norm(seg_n, axis=1)[:, None]
    cos_crease = math.cos(math.radians(crease_deg))
    prof, nrm, ends = [], [], []                        # ends[i]: (first, last) copy of vertex i
    for i in range(len(r)):
        if r[i] == 0.0 and i in (0, len(r) - 1):        # a pole: the normal is the axis
            cand = [np.array([0.0, -1.0 if i == 0 else 1.0])]
        elif i == 0 or i == len(r) - 1:
            cand = [seg_n[min(i, len(seg_n) - 1)]]
        elif float(seg_n[i - 1] @ seg_n[i]) < cos_crease:
            cand = [seg_n[i - 1], seg_n[i]]
        else:
            m = seg_n[i - 1] + seg_n[i]
            cand = [m / np.linalg.norm(m)]
        ends.append((len(prof), len(prof) + len(cand) - 1))
        for c in cand:
            prof.append((r[i], z[i]))
            nrm.append(c)
    prof, nrm = np.array(prof), np.array(nrm)
    phi = 2.0 * math.pi * np.arange(around) / around
    cos, sin = np.cos(phi), np.sin(phi)
    points = np.stack([np.outer(prof[:, 0], cos), np.outer(prof[:, 0], sin),
                       np.repeat(prof[:, 1:2], around, axis=1)], axis=2).reshape(-1, 3)
    normals = np.stack([np.outer(nrm[:, 0], cos), np.outer(nrm[:, 0], sin),
                        np.repeat(nrm[:, 1:2], around, axis=1)], axis=2).reshape(-1, 3)
    tris = []
    k = np.arange(around)
    k1 = (k + 1) % around
    for i in range(len(r) - 1):
        a, b = ends[i][1], ends[i + 1][0]              # this segment's ends
        if r[i] > 0.0:                                 # (a pole ring is one point: no sliver)
            tris.append(np.c_[a * around + k, a * around + k1, b * around + k1])
        if r[i + 1] > 0.0:
            tris.append(np.c_[a * around + k, b * around + k1, b * around + k])
    return points, normals, np.concatenate(tris).astype(np.int64)
