"""Derived material and contact parameters: each one computed here, and only here.

The scene (``core/scene.py``), the time-step choice (``core/simulation.py``) and the
stability check (``core/stability.py``) all need the same handful of numbers that follow
from the ``[material]`` and ``[liquid]`` tables: the Walton-Braun unloading stiffness, the
tangential stiffness K0 and its Mindlin ratio, the Rayleigh time, the contact times, the
critical step of the leapfrog integrator and the bridge dashpot.  They take them from
this module so the formulas cannot drift apart.

Every function is plain floating-point arithmetic on scalars (SI units in and out).  The
order of the operations is part of the contract: the engine's results, and Table 4.3 of
``pancoat validate collisions``, are reproduced to the last bit only while it stays as
written.  Section numbers (§N) refer to ``docs/physics.md``; equation numbers to the
dissertation.
"""
from __future__ import annotations

import functools
import math

__all__ = [
    "unloading_stiffness", "restitution_from_stiffness", "mindlin_ratio", "tangential_stiffness",
    "shear_modulus", "rayleigh_time", "hertz_effective_modulus", "hertz_damping_ratio",
    "loading_half_period", "unloading_half_period", "walton_braun_contact_time",
    "critical_time_step", "dashpot_coefficient", "dashpot_explicit_limit",
    "walton_braun_release", "hertz_spring_energy", "hertz_release_fraction",
]


# -- normal spring (§3, Eq. 2.31-2.32, 4.11) ------------------------------------------

def unloading_stiffness(k1: float, restitution: float) -> float:
    """Walton-Braun unloading stiffness k2 = k1 / e^2 [N/m] (§3, Eq. 2.32, 4.11).

    Parameters
    ----------
    k1 : float
        Loading stiffness [N/m].
    restitution : float
        Coefficient of restitution e in (0, 1] [-].

    Returns
    -------
    float
        k2 [N/m], so that e = sqrt(k1 / k2).
    """
    return k1 / restitution**2


def restitution_from_stiffness(k1: float, k2: float) -> float:
    """Restitution of the Walton-Braun spring, e = sqrt(k1 / k2) [-] (§3, Eq. 2.32).

    Parameters
    ----------
    k1, k2 : float
        Loading and unloading stiffness [N/m].
    """
    return math.sqrt(k1 / k2)


def hertz_effective_modulus(youngs_modulus: float, poisson_ratio: float) -> float:
    """E* = E / (2 (1 - nu^2)) [Pa] for two bodies of one material (§3, Eq. 2.31).

    Parameters
    ----------
    youngs_modulus : float
        E [Pa].
    poisson_ratio : float
        nu [-].
    """
    return youngs_modulus / (2.0 * (1.0 - poisson_ratio ** 2))


def hertz_damping_ratio(restitution: float) -> float:
    """beta = ln e / sqrt(ln^2 e + pi^2) [-] of the Hertz viscoelastic damping (§3).

    Parameters
    ----------
    restitution : float
        e in (0, 1] [-].

    Returns
    -------
    float
        beta <= 0; 0.0 for e = 1 (no damping).
    """
    e = restitution
    return (math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi ** 2)) if e < 1 else 0.0


# -- the energy a start overlap releases (docs/numerics.md "Start overlaps") ------------

def walton_braun_release(k1, k2, delta):
    """Energy a Walton-Braun contact releases from a start overlap delta [J]:
    k1^2 delta^2 / (2 k2) = e^2 k1 delta^2 / 2.

    The contact's first step loads it along k1 (delta_max = delta); it then unloads along
    k2 and leaves the surfaces at delta (1 - k1/k2), having pushed with
    (1/2) k2 (delta k1/k2)^2.  No path releases more: a reload along k1 stores less than
    it took.  Works on arrays.

    Parameters
    ----------
    k1, k2 : float
        Loading and unloading stiffness [N/m].
    delta : float or ndarray
        Start overlap [m].
    """
    return 0.5 * k1 * k1 * delta * delta / k2


def hertz_spring_energy(e_star, r_star, delta):
    """Elastic energy of a Hertz contact at overlap delta, the integral of
    (4/3) E* sqrt(R*) d^(3/2) from 0 to delta: (8/15) E* sqrt(R*) delta^(5/2) [J].
    Works on arrays.

    Parameters
    ----------
    e_star : float
        Effective modulus E* [Pa].
    r_star : float or ndarray
        Effective radius R* [m].
    delta : float or ndarray
        Overlap [m].
    """
    return (8.0 / 15.0) * e_star * r_star ** 0.5 * delta ** 2.5


@functools.lru_cache(maxsize=64)
def hertz_release_fraction(beta: float) -> float:
    """Share of :func:`hertz_spring_energy` that a free push-apart from rest releases
    under the damped Hertz law of core/_laws.pxd (the damping takes the rest) [-].

    With u = delta/delta0 and the time in units of sqrt(m*/(K delta0^(1/2))),
    K = (4/3) E* sqrt(R*), the law is u'' = -max(0, u^(3/2) + sqrt(5) |beta| u^(1/4) u'),
    free of delta0, m* and R*.  As the kinetic energy w(u) = u'^2/2 (units K delta0^(5/2))
    of the separation, dw/d(-u) = max(0, u^(3/2) - sqrt(5) |beta| u^(1/4) sqrt(2 w)),
    integrated here from u = 1 (w = 0) to u = 0 (RK4, 2000 steps, 1e-5 relative), and
    divided by the spring's 2/5.  1 for beta = 0 (e = 1); 0.724 for e = 0.707.

    Parameters
    ----------
    beta : float
        :func:`hertz_damping_ratio` (<= 0).
    """
    c = math.sqrt(5.0) * abs(beta)

    def force(u, w):
        f = u ** 1.5 - c * u ** 0.25 * math.sqrt(2.0 * max(w, 0.0))
        return f if f > 0.0 else 0.0

    steps = 2000
    h = 1.0 / steps
    w = 0.0
    for k in range(steps):
        u = 1.0 - k * h
        a = force(u, w)
        b = force(u - 0.5 * h, w + 0.5 * h * a)
        c2 = force(u - 0.5 * h, w + 0.5 * h * b)
        d = force(max(u - h, 0.0), w + h * c2)
        w += h / 6.0 * (a + 2.0 * b + 2.0 * c2 + d)
    return w / 0.4


# -- tangential spring (§3, Eq. 2.34, 4.12) --------------------------------------------

def mindlin_ratio(poisson_ratio: float) -> float:
    """Mindlin's ratio of tangential to normal stiffness, (1 - nu) / (1 - nu/2) [-] (§3, Eq. 4.12).

    Parameters
    ----------
    poisson_ratio : float
        nu [-].

    Returns
    -------
    float
        About 0.80 for nu = 0.33.
    """
    nu = poisson_ratio
    return (1.0 - nu) / (1.0 - nu / 2.0)


def tangential_stiffness(setting, k1: float, poisson_ratio: float, plastic_limit: float) -> float:
    """Initial tangential stiffness K0 [N/m] of Walton's incremental slip (§3, Eq. 2.34, 4.12).

    Parameters
    ----------
    setting : "mindlin", "song-eq-4.12" or float
        ``material.tangential_stiffness``.
    k1 : float
        The normal stiffness it scales [N/m].
    poisson_ratio : float
        nu [-].
    plastic_limit : float
        delta_y of Eq. 4.12 [m].

    Returns
    -------
    float
        - "mindlin": K0 = k1 (1 - nu) / (1 - nu/2), the dimensionally sound linear
          analogue of Mindlin.
        - "song-eq-4.12": K0 = 1.5 k1 delta_y^0.5 (1 - nu) / (1 - nu/2), Eq. 4.12 as
          printed (dimensionally unsound; about 111 N/m for Table 4.1).
        - a number: that number [N/m].
    """
    ratio = mindlin_ratio(poisson_ratio)
    if setting == "mindlin":
        return k1 * ratio
    if setting == "song-eq-4.12":
        return 1.5 * k1 * math.sqrt(plastic_limit) * ratio
    return float(setting)


# -- contact durations and the time step (§5, Eq. 2.3-2.4) ---------------------------

def shear_modulus(youngs_modulus: float, poisson_ratio: float) -> float:
    """G = E / (2 (1 + nu)) [Pa].

    Parameters
    ----------
    youngs_modulus : float
        E [Pa].
    poisson_ratio : float
        nu [-].
    """
    return youngs_modulus / (2.0 * (1.0 + poisson_ratio))


def rayleigh_time(radius: float, density: float, youngs_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time pi r sqrt(rho / G) / (0.1631 nu + 0.8766) [s] (§5), Hertz spheres' step ceiling.

    Parameters
    ----------
    radius : float
        Sphere radius r [m].
    density : float
        rho [kg/m^3].
    youngs_modulus : float
        E [Pa]; G = E / (2 (1 + nu)).
    poisson_ratio : float
        nu [-].
    """
    g_mod = shear_modulus(youngs_modulus, poisson_ratio)
    return math.pi * radius * math.sqrt(density / g_mod) / (0.1631 * poisson_ratio + 0.8766)


def loading_half_period(m_eff: float, k1: float) -> float:
    """Loading half-period (pi/2) sqrt(m_eff / k1) [s] of the Walton-Braun spring (§5).

    Parameters
    ----------
    m_eff : float
        Effective mass of the contact [kg].
    k1 : float
        Loading stiffness [N/m].
    """
    return 0.5 * math.pi * math.sqrt(m_eff / k1)


def unloading_half_period(m_eff: float, k2: float) -> float:
    """Unloading half-period (pi/2) sqrt(m_eff / k2) [s] of the Walton-Braun spring (§5).

    Parameters
    ----------
    m_eff : float
        Effective mass of the contact [kg].
    k2 : float
        Unloading stiffness [N/m]; with k2 = k1/e^2 this is e times the loading half-period.
    """
    return 0.5 * math.pi * math.sqrt(m_eff / k2)


def walton_braun_contact_time(m_eff: float, k1: float, restitution: float) -> float:
    """Walton-Braun contact time t_c = (pi/2) sqrt(m_eff / k1) (1 + e) [s] (§5).

    The loading half-period plus the unloading one, with e = sqrt(k1/k2).

    Parameters
    ----------
    m_eff : float
        Effective mass of the contact [kg].
    k1 : float
        Loading stiffness [N/m].
    restitution : float
        e [-].
    """
    return loading_half_period(m_eff, k1) * (1.0 + restitution)


def critical_time_step(m_eff: float, stiffness: float) -> float:
    """Leapfrog's stability limit on a linear spring, 2 sqrt(m_eff / k) [s] (Eq. 2.3-2.4, omega dt < 2).

    Parameters
    ----------
    m_eff : float
        Effective mass [kg].
    stiffness : float
        Spring stiffness k [N/m].
    """
    return 2.0 * math.sqrt(m_eff / stiffness)


# -- liquid bridge dashpot (§4, Eq. 2.55) ---------------------------------------------

def dashpot_coefficient(viscosity: float, r_star: float, separation: float) -> float:
    """Viscous bridge dashpot c = 6 pi mu R*^2 / S [N s/m] (§4, Eq. 2.55).

    Parameters
    ----------
    viscosity : float
        mu [Pa s].
    r_star : float
        Effective radius R* of the two surfaces [m].
    separation : float
        Gap S [m]; the stiffest dashpot takes the limiting separation S_c.
    """
    return 6.0 * math.pi * viscosity * r_star ** 2 / separation


def dashpot_explicit_limit(m_eff: float, c: float) -> float:
    """Largest dt an explicit update of a dashpot c survives, 2 m_eff / c [s] (§4).

    Parameters
    ----------
    m_eff : float
        Effective mass [kg].
    c : float
        Dashpot coefficient [N s/m]; ``math.inf`` is returned for c <= 0.
    """
    return 2.0 * m_eff / c if c > 0 else math.inf
