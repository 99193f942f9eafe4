"""Walton's tangential law while sliding (core/_laws.pxd, walton_tangential; docs/physics.md
§3): the force stays against the slip once k0 |ds| exceeds mu F_n, where Eq. 2.41's part
across the force would turn it past the slip."""
import math

import numpy as np
import pytest

from factories import FLOOR, scene_toml, sphere

from pancoat.core import derived
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation

G, K1, RHO, D = 9.81, 2.918e4, 1100.0, 0.008


@pytest.mark.parametrize("nudge", [0.0, 1e-6])
def test_a_sphere_sliding_down_a_steep_incline_keeps_its_friction_against_the_slip(nudge):
    """tan(theta) > 7/2 mu: a sphere cannot roll, it slides at g (sin theta - mu cos theta).
    A sideways start of 1 um/s must not turn the friction: across the slip it stays nil."""
    theta, mu, dt = 30.0, 0.1, 3e-6
    th = math.radians(theta)
    m = RHO * math.pi * D ** 3 / 6
    static = m * G * math.cos(th) / K1
    sim = Simulation(load_scene(scene_toml(
        gravity=[G * math.sin(th), 0.0, -G * math.cos(th)],
        run={"duration": 1.0, "dt": dt, "output_interval": 0.01},
        material={"density": RHO, "loading_stiffness": K1, "friction": mu, "restitution": 0.707},
        particles=sphere(D), floor=FLOOR,
        bodies=[{"position": [0.0, 0.0, D / 2 - static], "velocity": [0.0, nudge, 0.0]}])))
    sim.run(round(0.005 / dt))
    ts, vs, across = [], [], 0.0
    for k in range(11):
        ts.append(sim.time)
        vs.append(sim.state["velocity"][0].copy())
        for _ in range(round(0.003 / dt)):
            sim.run(1)
            f = sim.state["force_torque"][0]
            across = max(across, abs(f[1]) / abs(f[0]))
    vs = np.array(vs)
    a = np.polyfit(ts, vs[:, 0], 1)[0]
    assert a == pytest.approx(G * (math.sin(th) - mu * math.cos(th)), rel=5e-3), a
    assert across < 1e-3, across
    assert abs(vs[-1, 1]) <= max(10 * nudge, 1e-12), vs[-1]
    # the regime where Eq. 2.41 alone would swing: k0 |ds| over mu F_n well above 2
    k0 = derived.mindlin_ratio(0.33) * K1
    slip = vs[-1, 0] - 0.0          # the sphere's surface slides at about its centre's speed
    assert k0 * slip * dt / (mu * m * G * math.cos(th)) > 2.0
