"""pancoat bench's timing: the timed steps in chunks whose spread is printed beside the
figure (the figure itself is a benchmark's, not a test's business)."""
from pancoat import bench
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation


def test_time_steps_runs_every_step_in_its_chunks_and_reports_each():
    sim = Simulation(load_scene(bench.drum_scene("sphere", 40)))
    step0 = sim.engine.step
    r = bench.time_steps(sim, 70, 1, chunks=4)
    assert sim.engine.step - step0 == 50 + 70          # the warm-up, then exactly the timed steps
    rates = r["chunk_particle_steps_per_second"]
    assert len(rates) == 4 and all(x > 0 for x in rates)
    # the whole run's rate is the chunks' step-weighted harmonic mean (the contact count
    # after each chunk is taken outside its timing)
    steps = [70 * (c + 1) // 4 - 70 * c // 4 for c in range(4)]
    harmonic = sum(steps) / sum(k / x for k, x in zip(steps, rates))
    assert abs(r["particle_steps_per_second"] - harmonic) <= 1e-9 * harmonic
    assert r["steps"] == 70 and r["threads"] == 1
    # the contacts after each chunk, the last one the run's final count
    assert len(r["chunk_contacts"]) == 4 and r["chunk_contacts"][-1] == sum(sim.counts())
    assert r["mean_contacts"] == sum(r["chunk_contacts"]) / 4
    # fewer steps than chunks: one step a chunk, none lost
    r = bench.time_steps(sim, 3, 1, chunks=6)
    assert len(r["chunk_particle_steps_per_second"]) == 3
    assert sim.engine.step - step0 == 50 + 70 + 50 + 3


def _fake(rate, contacts):
    return dict(threads=1, particle_steps_per_second=rate, mean_contacts=contacts)


def test_targets_are_said_met_or_not_and_the_ratio_is_taken_apart():
    lines = bench.target_lines(_fake(8.8e6, 2300.0), _fake(3.1e6, 3450.0))
    assert lines[0].startswith("spheres") and lines[0].endswith(": met")
    assert lines[1].startswith("tablets") and lines[1].endswith(": met")
    # 8.8 / 3.1 = 2.84: not met; 1.5 x the contacts, so 1.89 x the cost of each
    assert "2.84 against <= 2: NOT met" in lines[2]
    assert "1.50 x the contacts" in lines[2] and "x 1.89 the cost of each" in lines[2]
    lines = bench.target_lines(_fake(5.9e6, 2300.0), _fake(2.99e6, 2300.0))
    assert lines[0].endswith("NOT met") and lines[1].endswith("NOT met")
    assert "1.97 against <= 2: met" in lines[2]
    # one shape timed: its line only
    assert len(bench.target_lines(None, _fake(3.1e6, 3450.0))) == 1
