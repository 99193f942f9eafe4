"""drum.settle_damping: Cundall's local damping in the settle phase only (docs/physics.md).
Each force component is scaled by 1 - alpha sign(F v): a free fall accelerates at
(1 - alpha) g, a throw against gravity decelerates at (1 + alpha) g, and once the drum
turns the motion is undamped again."""
import numpy as np
import pytest

from pancoat.core.scene import SceneError, load_scene
from pancoat.core.simulation import Simulation

from factories import scene_toml, sphere

G, DT = 9.81, 1e-5


def one_sphere(damping, velocity=(0.0, 0.0, 0.0), spin=(0.0, 0.0, 0.0), settle=0.02):
    """A sphere alone at the centre of a 20 cm drum (it meets no wall in 0.04 s)."""
    return Simulation(load_scene(scene_toml(
        run={"dt": DT, "duration": 0.02, "output_interval": 0.01},
        particles=sphere(0.008),
        drum={"diameter": 0.2, "width": 0.05, "speed_rpm": 10, "settle_time": settle, "settle_damping": damping},
        bodies=[{"position": [0.0, 0.0, 0.0], "velocity": list(velocity), "angular_velocity": list(spin)}])))


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.7])
def test_a_free_fall_in_the_settle_phase_accelerates_at_one_minus_alpha_g(alpha):
    sim = one_sphere(alpha)
    n = sim.settle_steps
    assert n == 2000
    v0 = sim.state["velocity"][0, 2]                  # v(-dt/2): half a step of gravity back, upward
    assert v0 == pytest.approx(0.5 * G * DT, rel=1e-12)
    sim.run(1)                                        # against the motion: (1 + alpha) g
    assert sim.state["velocity"][0, 2] == pytest.approx(v0 - (1.0 + alpha) * G * DT, rel=1e-12)
    v0 = sim.state["velocity"][0, 2]
    sim.run(n - 1)                                    # with it: (1 - alpha) g
    assert sim.state["velocity"][0, 2] == pytest.approx(v0 - (n - 1) * (1.0 - alpha) * G * DT, rel=1e-9)
    # the drum turns: no damping any more, the full g
    v1 = sim.state["velocity"][0, 2]
    sim.run(1000)
    assert sim.engine.damping == 0.0
    assert sim.state["velocity"][0, 2] == pytest.approx(v1 - 1000 * G * DT, rel=1e-9)


def test_a_throw_against_gravity_decelerates_at_one_plus_alpha_g():
    alpha = 0.3
    sim = one_sphere(alpha, velocity=(0.0, 0.0, 1.0))
    v0 = sim.state["velocity"][0, 2]
    sim.run(1000)                                     # 0.01 s: still rising (1 m/s against 0.13 m/s lost)
    assert sim.state["velocity"][0, 2] > 0
    assert sim.state["velocity"][0, 2] == pytest.approx(v0 - 1000 * (1.0 + alpha) * G * DT, rel=1e-9)


def test_the_damping_leaves_a_free_spin_alone_and_needs_the_settle_phase():
    """No torque on a free body: its spin is untouched; and without a settle phase the
    key does nothing, which --explain says."""
    sim = one_sphere(0.5, spin=(0.0, 3.0, 0.0))
    sim.run(500)
    assert np.array_equal(sim.state["omega_world"][0], [0.0, 3.0, 0.0])
    none = one_sphere(0.5, settle=0.0)
    assert none.settle_steps == 0 and "settle_damping has no effect" in none.explain()
    assert "Cundall damping 0.5" in sim.explain()
    integrate = [line for line in sim.explain().splitlines() if " integrate " in line]
    assert len(integrate) == 1 and f"Cundall damping 0.5 in the first {sim.settle_steps} steps" in integrate[0]
    assert "Cundall" not in [line for line in none.explain().splitlines() if " integrate " in line][0]


def test_a_damped_settle_brings_a_bed_to_rest():
    """Twenty tablets dropped into a small drum: after the same 0.7 s the damped bed is
    at rest (its kinetic energy a millionth of the undamped one's, which keeps tablets
    rocking on their convex faces: the contact laws do not damp rolling)."""
    from factories import TABLET_8MM

    def bed(alpha):
        sim = Simulation(load_scene(scene_toml(
            run={"duration": 0.01, "output_interval": 0.01},
            material={"density": 1200.0}, particles=TABLET_8MM | {"count": 20},
            drum={"diameter": 0.05, "width": 0.02, "settle_time": 0.7, "settle_damping": alpha})))
        sim.run(sim.settle_steps)
        return sim.energy()[0]

    undamped, damped = bed(0.0), bed(0.3)
    assert damped < 1e-6 * undamped, (damped, undamped)


@pytest.mark.parametrize("value", [1.0, -0.1, "x"])
def test_settle_damping_is_checked_at_load(value):
    with pytest.raises(SceneError) as e:
        load_scene(scene_toml(particles=sphere(0.008) | {"count": 4},
                              drum={"diameter": 0.1, "width": 0.02, "settle_damping": value}))
    assert e.value.key == "drum.settle_damping"
