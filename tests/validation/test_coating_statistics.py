"""Coating statistics with the real ray caster: a bed of tablets reshuffled at random
between passes (Kalbag et al. 2008, Kalbag & Wassgren 2009) coats as a sum of independent
passes, so its inter-tablet CoV falls as t^-1/2: the fitted exponent b is 1/2 within 0.05."""
import math

import numpy as np

from pancoat.core import coating_analysis as ca
from pancoat.core import spray
from pancoat.core._spray import RayTracer, kernel_shape
from pancoat.core.scene import load_scene

from factories import TABLET_8MM, scene_toml, table


def _random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


def test_a_reshuffled_bed_coats_as_t_to_the_minus_half():
    rng = np.random.default_rng(3)
    text = scene_toml(particles=TABLET_8MM, bodies=[{"position": [0.0, 0.0, 0.0], "fixed": True}])
    text += table("spray", {"position": [0.0, 0.0, 0.12], "direction": [0.0, 0.0, -1.0], "pattern": "fan",
                            "half_angles_deg": [30, 12], "rate": 1e-3, "solids_fraction": 0.1, "start": 0.0},
                  array=True)
    sc = load_scene(text)
    geom = sc.particles.geometry
    nz = spray.place(sc.sprays[0], 0, sc)
    # one layer of 400 sites on a 10 mm square grid, the spray's footprint over part of it
    g = (np.arange(20) - 9.5) * 0.010
    sites = np.array([[x, y, 0.0] for x in g for y in g])
    n, passes, rays = len(sites), 48, 6000
    tracer = RayTracer(n, kernel_shape(geom), 0.0, 0.0, None)
    origin = np.tile(nz.position, (rays, 1))
    direction = np.empty((rays, 3))
    target = np.empty(rays, np.intc)
    t_hit, body, region = np.empty(rays), np.empty((rays, 3)), np.empty(rays, np.int8)
    hits = np.zeros((passes, n))
    total = np.zeros(n)
    for k in range(passes):
        seat = rng.permutation(n)              # tablet i sits at site seat[i] in this pass
        pos = np.ascontiguousarray(sites[seat])
        quat = np.ascontiguousarray(_random_quaternions(rng, n))
        spray.gun_rays(nz, rays, 11, k, direction)
        tracer.trace(pos, quat, origin, direction, target, t_hit, body, region)
        on = target >= 0
        total += np.bincount(target[on], minlength=n)
        hits[k] = total
    assert 0.05 < hits[0].astype(bool).mean() < 0.5        # a pass coats only part of the bed
    t = np.arange(1, passes + 1, dtype=float)
    cov = ca.cov_series(t, hits)
    sel = t >= 4
    a, b, b_err = ca.fit_power_law(t[sel], cov[sel])
    assert abs(b - 0.5) < 0.05, (b, b_err)
    # and CoV sqrt(t) is the one-pass CoV, as for independent passes
    one_pass = hits[0]
    assert math.isclose(cov[-1] * math.sqrt(passes), ca.cov(one_pass), rel_tol=0.15)
