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
    # the whole run's rate is the chunks' (step-weighted harmonic) mean, plus the loop
    assert r["particle_steps_per_second"] <= max(rates) * (1 + 1e-9)
    assert r["particle_steps_per_second"] >= 0.5 * min(rates)
    assert r["steps"] == 70 and r["threads"] == 1
    # fewer steps than chunks: one step a chunk, none lost
    r = bench.time_steps(sim, 3, 1, chunks=6)
    assert len(r["chunk_particle_steps_per_second"]) == 3
    assert sim.engine.step - step0 == 50 + 70 + 50 + 3
