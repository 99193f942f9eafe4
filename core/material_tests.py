"""Material keys from single-particle tests: an indentation curve (Oliver-Pharr) and a
drop test's rebounds.  Each helper returns the estimate with its standard uncertainty and
the scene keys it implies (``pancoat material``; docs/physics.md, section 14).

Indentation (Sec. 3.2, Eq. 3.1-3.6; Oliver & Pharr 1992, J. Mater. Res. 7, 1564).  The
upper ``fit_fraction`` of the unloading branch (by load) is fitted with Eq. 3.1,

    P = P_max ((h - h_0) / (h_m - h_0))^n,

by Gauss-Newton in (h_0, n); then S = n P_max / (h_m - h_0) (Eq. 3.2), the contact depth
h_c = h_m - eps P_max / S (Eq. 3.3), the projected contact area A_c(h_c) of the indenter,
the reduced modulus E_r = (sqrt(pi) / 2) S / sqrt(A_c) (Eq. 3.4, which the dissertation
prints as S / A_c, a misprint: E_r is a pressure), the sample's modulus from
1/E_r = (1 - nu^2)/E + (1 - nu_i^2)/E_i (Eq. 3.5, printed with nu_i^2 / E_i in its second
term, also a misprint) and the hardness H = P_max / A_c (Eq. 3.6).  eps follows from the
fitted exponent (Pharr & Bolshakov 2002, J. Mater. Res. 17, 2660), which gives Table 3.1's
values: 1 for n = 1 (flat), 0.75 for n = 1.5 (paraboloid), 0.727 for n = 2 (cone).

The uncertainty of E and H is the fit's: the covariance of (h_0, n) from the residuals
(s^2 (J^T J)^-1), carried to E and H by their derivatives (the delta method).  It says how
well the curve determines them, not how much tablets differ: indent several and combine.

Drop test (Sec. 4.3): the coefficient of restitution of each drop is sqrt(h_rebound /
h_drop) (or v_out / v_in); the relative energy loss is 1 - e^2, and the Walton-Braun law
takes material.restitution = e (k2 = k1 / e^2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: units the readers accept, to metres and newtons
LENGTH_UNITS = {"nm": 1e-9, "um": 1e-6, "mm": 1e-3, "m": 1.0}
FORCE_UNITS = {"uN": 1e-6, "mN": 1e-3, "N": 1.0}
INDENTERS = ("sphere", "berkovich")


class MaterialTestError(ValueError):
    """Bad test data or options: the message names the file or the option."""


@dataclass(frozen=True)
class Estimate:
    """A value with its standard uncertainty, in SI units."""

    value: float
    sd: float
    unit: str

    def to_dict(self) -> dict:
        return {"value": self.value, "sd": self.sd, "unit": self.unit}


@dataclass(frozen=True)
class Indentation:
    """An Oliver-Pharr analysis (module docstring); lengths in m, forces in N, moduli in Pa."""

    youngs_modulus: Estimate
    hardness: Estimate
    reduced_modulus: Estimate
    stiffness: Estimate              # S [N/m]
    exponent: Estimate               # n of Eq. 3.1
    final_depth: Estimate            # h_0 [m]
    contact_depth: float             # h_c [m]
    contact_area: float              # A_c [m^2]
    epsilon: float
    max_load: float                  # P_max [N]
    max_depth: float                 # h_m [m]
    fit_points: int
    fit_rms: float                   # [N]
    indenter: str
    options: dict = field(default_factory=dict)
    warnings: tuple = ()

    @property
    def keys(self) -> dict:
        """The scene keys the test implies, with their uncertainty."""
        return {"material.youngs_modulus": self.youngs_modulus}

    def to_dict(self) -> dict:
        out = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            out[k] = v.to_dict() if isinstance(v, Estimate) else v
        out["keys"] = {k: e.to_dict() for k, e in self.keys.items()}
        return out


@dataclass(frozen=True)
class DropTest:
    """Restitution from drops: per drop e_i, their mean and its standard error."""

    restitution: Estimate
    per_drop: tuple
    energy_loss: Estimate            # 1 - e^2

    @property
    def keys(self) -> dict:
        return {"material.restitution": self.restitution}

    def to_dict(self) -> dict:
        return {"restitution": self.restitution.to_dict(), "per_drop": list(self.per_drop),
                "energy_loss": self.energy_loss.to_dict(),
                "keys": {k: e.to_dict() for k, e in self.keys.items()}}


# ------------------------------------------------------------------ reading
def _unit(name: str, table: dict, what: str) -> float:
    if name not in table:
        raise MaterialTestError(f"{what} = {name!r}: allowed are {', '.join(table)}")
    return table[name]


def read_columns(path: str, ncol: int = 2) -> np.ndarray:
    """The first ``ncol`` numeric columns of a CSV (comma, semicolon, tab or blank
    separated; a header line and # comments skipped), as an (N, ncol) array."""
    try:
        with open(path, newline="") as f:
            text = f.read()
    except OSError as e:
        raise MaterialTestError(f"{path}: cannot read ({e.strerror or e})") from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c for c in (line.replace(";", ",").replace("\t", ",").replace(" ", ",").split(",")) if c]
        try:
            vals = [float(c) for c in cells[:ncol]]
        except ValueError:
            if rows:
                raise MaterialTestError(f"{path}, line {lineno}: {line!r} is not {ncol} numbers") from None
            continue                                  # the header
        if len(vals) < ncol:
            raise MaterialTestError(f"{path}, line {lineno}: {ncol} columns needed, found {len(vals)}")
        if not all(math.isfinite(v) for v in vals):
            raise MaterialTestError(f"{path}, line {lineno}: a value is not finite")
        rows.append(vals)
    if not rows:
        raise MaterialTestError(f"{path}: no numbers found (expected {ncol} columns)")
    return np.array(rows, float)


def read_curve(path: str, depth_unit: str = "nm", load_unit: str = "mN"):
    """(depth [m], load [N]) of an indentation curve: columns depth, load."""
    d = read_columns(path, 2)
    return d[:, 0] * _unit(depth_unit, LENGTH_UNITS, "--depth-unit"), d[:, 1] * _unit(load_unit, FORCE_UNITS,
                                                                                       "--load-unit")


# ------------------------------------------------------------------ Oliver-Pharr
def epsilon_of_exponent(n: float) -> float:
    """eps of Eq. 3.3 for the power-law exponent n (Pharr & Bolshakov 2002, Eq. 12):
    eps = n (1 - 2 (n - 1) Gamma(n / (2 (n - 1))) / (sqrt(pi) Gamma(1 / (2 (n - 1)))));
    1 at n = 1 (its limit, a flat punch)."""
    if n <= 1.0 + 1e-9:
        return 1.0
    a, b = n / (2.0 * (n - 1.0)), 1.0 / (2.0 * (n - 1.0))
    # Gamma(a) / Gamma(b) through logs: both grow fast as n -> 1
    ratio = math.exp(math.lgamma(a) - math.lgamma(b))
    return n * (1.0 - 2.0 * (n - 1.0) * ratio / math.sqrt(math.pi))


def contact_area(h_c: float, indenter: str, diameter: float) -> float:
    """Projected contact area A_c [m^2] at contact depth h_c: a sphere of ``diameter``,
    pi (2 R h_c - h_c^2) (h_c up to R); an ideal Berkovich pyramid, 24.5 h_c^2."""
    if indenter == "berkovich":
        return 24.5 * h_c * h_c
    r = 0.5 * diameter
    h = min(h_c, r)
    return math.pi * (2.0 * r * h - h * h)


def _residual_and_jacobian(h, p, p_max, h_m, h0, n):
    """Residuals of Eq. 3.1 and their model's derivatives in (h_0, n):
    dP/dh_0 = P n (1/(h_m - h_0) - 1/(h - h_0)), dP/dn = P ln u."""
    u = (h - h0) / (h_m - h0)
    model = p_max * u ** n
    jac = np.column_stack([model * n * (1.0 / (h_m - h0) - 1.0 / (h - h0)), model * np.log(u)])
    return p - model, jac


def _fit_unloading(h, p, p_max, h_m):
    """Gauss-Newton on Eq. 3.1 in (h_0, n); returns h_0, n, their covariance, rms."""
    # start: n = 1.5, h_0 from the lowest fitted point on that curve
    n = 1.5
    span = h_m - h.min()
    h0 = h.min() - span * ((p.min() / p_max) ** (1.0 / n)) / (1.0 - (p.min() / p_max) ** (1.0 / n) + 1e-12)
    h0 = min(h0, h.min() - 1e-6 * span)
    lam = 1e-3
    for _ in range(200):
        r, jac = _residual_and_jacobian(h, p, p_max, h_m, h0, n)
        jtj = jac.T @ jac
        g = jac.T @ r
        step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj)), g)
        h0_new, n_new = h0 + step[0], n + step[1]
        if h0_new >= h.min() or n_new <= 0.2:
            lam *= 10.0
            continue
        r_new = p - p_max * ((h - h0_new) / (h_m - h0_new)) ** n_new
        if r_new @ r_new <= r @ r:
            h0, n, lam = h0_new, n_new, max(lam / 10.0, 1e-12)
            if abs(step[0]) < 1e-12 * span and abs(step[1]) < 1e-10:
                break
        else:
            lam *= 10.0
            if lam > 1e12:
                break
    r, jac = _residual_and_jacobian(h, p, p_max, h_m, h0, n)
    dof = max(len(h) - 2, 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.inv(jac.T @ jac)
    return h0, n, cov, math.sqrt(float(r @ r) / len(h))


def _moduli(h0, n, p_max, h_m, indenter, diameter, eps_fixed, nu, e_i, nu_i):
    """(E, H, E_r, S, h_c, A_c, eps) from the fitted (h_0, n) (module docstring)."""
    s = n * p_max / (h_m - h0)
    eps = eps_fixed if eps_fixed is not None else epsilon_of_exponent(n)
    h_c = h_m - eps * p_max / s
    if not h_c > 0.0:
        raise MaterialTestError(f"the contact depth h_c = {h_c:.3g} m is not positive: the unloading branch "
                                f"is too steep for eps = {eps:.3g} (check the depth and load units)")
    a_c = contact_area(h_c, indenter, diameter)
    e_r = 0.5 * math.sqrt(math.pi) * s / math.sqrt(a_c)
    comp = 1.0 / e_r - (1.0 - nu_i * nu_i) / e_i
    if not comp > 0.0:
        raise MaterialTestError(f"the reduced modulus {e_r:.3g} Pa is not below the indenter's "
                                f"E_i / (1 - nu_i^2) = {e_i / (1 - nu_i * nu_i):.3g} Pa: check --indenter-modulus")
    e = (1.0 - nu * nu) / comp
    return e, p_max / a_c, e_r, s, h_c, a_c, eps


def oliver_pharr(depth, load, *, indenter: str = "sphere", indenter_diameter: float = 1.5e-3,
                 indenter_modulus: float = 200e9, indenter_poisson: float = 0.3, poisson: float = 0.33,
                 fit_fraction: float = 0.8, epsilon: float | None = None) -> Indentation:
    """Young's modulus and hardness of a sample from its indentation curve (module
    docstring).  ``depth`` [m] and ``load`` [N] in the order measured: loading to the
    peak load, then unloading; the unloading branch is what follows the peak.

    Defaults: the dissertation's indenter, a 1.5 mm steel ball (E_i = 200 GPa, nu_i =
    0.3), and the scene's default Poisson ratio 0.33."""
    h = np.asarray(depth, float)
    p = np.asarray(load, float)
    if indenter not in INDENTERS:
        raise MaterialTestError(f"--indenter = {indenter!r}: allowed are {', '.join(INDENTERS)}")
    for name, v in (("--indenter-diameter", indenter_diameter), ("--indenter-modulus", indenter_modulus)):
        if not (math.isfinite(v) and v > 0):
            raise MaterialTestError(f"{name} = {v!r}: must be > 0")
    for name, v in (("--poisson", poisson), ("--indenter-poisson", indenter_poisson)):
        if not (math.isfinite(v) and 0 <= v < 0.5):
            raise MaterialTestError(f"{name} = {v!r}: must be in [0, 0.5)")
    if not 0.2 <= fit_fraction <= 1.0:
        raise MaterialTestError(f"--fit-fraction = {fit_fraction!r}: must be in [0.2, 1]")
    if epsilon is not None and not 0.5 <= epsilon <= 1.0:
        raise MaterialTestError(f"--epsilon = {epsilon!r}: must be in [0.5, 1]")
    if h.shape != p.shape or h.ndim != 1 or len(h) < 6:
        raise MaterialTestError("the curve needs at least 6 points of (depth, load)")
    k = int(np.argmax(p))
    p_max, h_m = float(p[k]), float(h[k])
    if not p_max > 0:
        raise MaterialTestError("the largest load is not positive: no indentation")
    h_un, p_un = h[k + 1:], p[k + 1:]
    sel = p_un >= (1.0 - fit_fraction) * p_max
    h_fit, p_fit = h_un[sel], p_un[sel]
    if len(h_fit) < 4:
        raise MaterialTestError(f"only {len(h_fit)} points on the upper {fit_fraction:.0%} of the unloading "
                                f"branch (after the peak load): at least 4 are needed")
    if np.any(np.diff(h_fit) >= 0) or not np.all(h_fit < h_m):
        raise MaterialTestError("the unloading branch's depth does not fall steadily after the peak load: "
                                "is the file in the order measured (loading, then unloading)?")
    h0, n, cov, rms = _fit_unloading(h_fit, p_fit, p_max, h_m)
    args = (p_max, h_m, indenter, indenter_diameter, epsilon, poisson, indenter_modulus, indenter_poisson)
    e, hard, e_r, s, h_c, a_c, eps = _moduli(h0, n, *args)
    # the delta method: derivatives of (E, H, E_r, S) in (h_0, n) by central differences
    steps = (max(1e-6 * (h_m - h0), 1e-15), 1e-6 * n)
    jac = np.zeros((4, 2))
    for j, d in enumerate(steps):
        lo = list((h0, n)); hi = list((h0, n))
        lo[j] -= d; hi[j] += d
        a = _moduli(*lo, *args)
        b = _moduli(*hi, *args)
        jac[:, j] = [(b[i] - a[i]) / (2 * d) for i in range(4)]
    sd = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", jac, cov, jac), 0.0))
    warnings = []
    if h0 < 0.0:
        warnings.append(f"the fitted final depth h_0 = {h0 * 1e6:.3g} um is negative (above the surface): "
                        f"check the depth's zero, or the curve is not Eq. 3.1's shape")
    if indenter == "sphere" and h_c > 0.5 * indenter_diameter:
        warnings.append(f"the contact depth {h_c * 1e3:.3g} mm exceeds the ball's radius: A_c is capped at "
                        f"the ball's cross-section")
    return Indentation(
        youngs_modulus=Estimate(e, float(sd[0]), "Pa"), hardness=Estimate(hard, float(sd[1]), "Pa"),
        reduced_modulus=Estimate(e_r, float(sd[2]), "Pa"), stiffness=Estimate(s, float(sd[3]), "N/m"),
        exponent=Estimate(n, math.sqrt(cov[1, 1]), ""), final_depth=Estimate(h0, math.sqrt(cov[0, 0]), "m"),
        contact_depth=h_c, contact_area=a_c, epsilon=eps, max_load=p_max, max_depth=h_m,
        fit_points=int(len(h_fit)), fit_rms=rms, indenter=indenter,
        options=dict(indenter_diameter=indenter_diameter, indenter_modulus=indenter_modulus,
                     indenter_poisson=indenter_poisson, poisson=poisson, fit_fraction=fit_fraction,
                     epsilon="from n" if epsilon is None else epsilon), warnings=tuple(warnings))


def unloading_curve(result: Indentation, h):
    """Eq. 3.1 with the fitted (h_0, n), for plotting."""
    u = np.clip((np.asarray(h, float) - result.final_depth.value) / (result.max_depth - result.final_depth.value),
                0.0, None)
    return result.max_load * u ** result.exponent.value


# ------------------------------------------------------------------ drop test
def drop_restitution(before, after, kind: str = "height") -> DropTest:
    """Restitution from drops: ``before``/``after`` the drop and rebound heights (kind
    "height": e = sqrt(after / before)) or the impact and rebound speeds ("speed":
    e = after / before), one pair per drop.  The estimate is the mean of the drops' e and
    its standard error (sd / sqrt(N); with one drop, no uncertainty: nan)."""
    b = np.asarray(before, float)
    a = np.asarray(after, float)
    if kind not in ("height", "speed"):
        raise MaterialTestError(f"--columns = {kind!r}: allowed are height, speed")
    if b.shape != a.shape or b.ndim != 1 or len(b) == 0:
        raise MaterialTestError("one (before, after) pair per drop is needed")
    if np.any(b <= 0) or np.any(a < 0):
        bad = int(np.nonzero((b <= 0) | (a < 0))[0][0]) + 1
        raise MaterialTestError(f"drop {bad}: the {kind}s must be > 0 before and >= 0 after")
    if np.any(a > b):
        bad = int(np.nonzero(a > b)[0][0]) + 1
        raise MaterialTestError(f"drop {bad}: the rebound {kind} {a[bad - 1]:g} exceeds the drop's "
                                f"{b[bad - 1]:g}: e > 1 (are the columns swapped?)")
    e = np.sqrt(a / b) if kind == "height" else a / b
    mean = float(np.mean(e))
    se = float(np.std(e, ddof=1) / math.sqrt(len(e))) if len(e) > 1 else math.nan
    return DropTest(restitution=Estimate(mean, se, ""), per_drop=tuple(float(x) for x in e),
                    energy_loss=Estimate(1.0 - mean * mean, 2.0 * mean * se, ""))
