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


def test_the_cost_ratio_is_taken_apart_into_contacts_and_cost_per_contact():
    # 8.8 / 3.1 = 2.84 = 1.5 x the contacts x 1.89 the cost of each
    line = bench.ratio_line(_fake(8.8e6, 2300.0), _fake(3.1e6, 3450.0))
    assert line.startswith("2.84 = 1.50 x the contacts (3450 against 2300")
    assert line.endswith("x 1.89 the cost of each")
    # as many contacts: the whole ratio is the cost of each
    line = bench.ratio_line(_fake(5.9e6, 2300.0), _fake(2.95e6, 2300.0))
    assert line.startswith("2.00 = 1.00 x the contacts") and line.endswith("x 2.00 the cost of each")


def test_bench_prints_only_what_it_measured(capsys):
    """A tiny bench end to end; it prints no figure of another code (it did not measure
    them here)."""
    import argparse
    args = argparse.Namespace(threads="1", steps=20, settle=0.0, spin=0.0, count=30,
                              shapes="sphere,tablet", json=None)
    assert bench.main(args) == 0
    out = capsys.readouterr().out
    assert "particle-steps/s" in out and "tablet/sphere cost ratio on 1 thread(s)" in out
    assert "the cost of each" in out
    # the peers are only pointed to: no line that names them carries a figure
    peer_lines = [line for line in out.splitlines() if "LIGGGHTS" in line or "Yade" in line]
    assert peer_lines and not any(ch.isdigit() for line in peer_lines for ch in line), peer_lines
