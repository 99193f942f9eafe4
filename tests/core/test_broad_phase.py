"""The cell-list neighbour list against the brute-force O(N^2) oracle."""
import numpy as np
import pytest

from factories import TABLET_8MM, scene_toml, sphere
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation

DRUM = {"diameter": 0.15, "width": 0.04, "speed_rpm": 20}


def brute_force_pairs(pos, cutoff, fixed):
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    i, j = np.nonzero(np.triu(d < cutoff, k=1))
    keep = ~(fixed[i] & fixed[j])
    return set(zip(i[keep].tolist(), j[keep].tolist()))


@pytest.mark.parametrize("shape", ["tablet", "sphere"])
def test_cell_list_equals_brute_force_on_a_settling_bed(shape):
    part = TABLET_8MM if shape == "tablet" else sphere(0.00756)
    sim = Simulation(load_scene(scene_toml(run={"dt": 1e-5}, particles=part | {"count": 400}, drum=DRUM)))
    rng = np.random.default_rng(3)
    for _ in range(4):
        sim.run(int(rng.integers(500, 3000)))
        i, j = sim.engine.neighbour_pairs()
        assert np.all(i < j)
        # sorted by (i, j): the history merge relies on it
        key = i.astype(np.int64) * sim.n + j
        assert np.all(np.diff(key) > 0)
        got = set(zip(i.tolist(), j.tolist()))
        want = brute_force_pairs(sim.state["position"], sim.engine.cutoff, sim.state["fixed"].astype(bool))
        assert got == want
        assert len(want) > 50      # the bed is dense enough to mean something


def test_scattered_particles_do_not_make_a_huge_grid():
    """Two far-apart bodies: the grid is coarsened instead of allocating (extent/cell)^3 cells."""
    text = scene_toml(gravity=[0, 0, 0], particles=sphere(0.001),
                      bodies=[{"position": [0, 0, 0]}, {"position": [1000.0, 1000.0, 1000.0]},
                              {"position": [0.0009, 0, 0]}])
    sim = Simulation(load_scene(text))
    i, j = sim.engine.neighbour_pairs()
    assert set(zip(i.tolist(), j.tolist())) == {(0, 2)}


def test_growing_the_pair_list_keeps_history_bit_for_bit(monkeypatch):
    """A list that starts far too small is grown during rebuilds (restoring the old list
    and its contact history first); the trajectory must not notice."""
    text = scene_toml(run={"dt": 1e-5}, particles=TABLET_8MM | {"count": 300}, drum=DRUM)

    def run():
        sim = Simulation(load_scene(text))
        sim.run(3000)
        return sim

    ref = run()
    monkeypatch.setattr(Simulation, "PAIRS_PER_PARTICLE", 0)     # start at 16 pairs
    small = run()
    assert small.engine.capacity > 16 and small.engine.npairs > 16
    assert small.engine.capacity < ref.engine.capacity
    for k in ("position", "orientation", "velocity", "omega_world"):
        assert np.array_equal(ref.state[k], small.state[k]), k
