"""Drive a Simulation to its duration, writing frames: the loop the CLI and GUI share.

``run_chunks`` is a generator: it advances the engine in chunks short enough that an
interrupt (Ctrl-C, SIGTERM, a GUI's Stop) takes effect promptly, and yields a
:class:`Progress` after each chunk.  It imports no Qt and no VTK.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from .simulation import Simulation

#: wall-clock length of one chunk between yields [s]
CHUNK_SECONDS = 0.2


@dataclass(frozen=True)
class Progress:
    time: float             # simulated [s]
    duration: float         # simulated total [s]
    steps: int
    steps_per_second: float
    eta_seconds: float
    frames: int
    #: wall time so far in the engine's steps (with the per-chunk guard) and in taking
    #: and writing frames [s]; the rest of the wall time is Python around them
    engine_seconds: float = 0.0
    output_seconds: float = 0.0

    @property
    def fraction(self) -> float:
        return min(1.0, self.time / self.duration) if self.duration > 0 else 1.0


def run_chunks(sim: Simulation, writer=None, duration: float | None = None):
    """Run ``sim`` to ``duration`` (default: the settle phase plus the scene's
    run.duration), writing a frame every ``output.interval`` (default
    ``run.output_interval``; and one at t = 0) when a writer is given."""
    scene = sim.scene
    duration = getattr(sim, "total_duration", scene.run.duration) if duration is None else duration
    total = int(round(duration / sim.dt))
    # [output].interval (default run.output_interval), as a whole number of steps
    every = max(1, int(round(scene.output.frame_interval(scene.run) / sim.dt)))
    frames = 0
    engine_s = output_s = 0.0
    timing = getattr(writer, "note_timing", None)
    if writer is not None and sim.step == 0:
        t0 = time.perf_counter()
        writer.write(sim.frame(getattr(writer, "fields", None)))
        output_s += time.perf_counter() - t0
        frames += 1
    t_start = time.perf_counter()
    step0 = sim.step
    chunk = 16
    while sim.step < total:
        next_out = (sim.step // every + 1) * every
        n = min(chunk, next_out - sim.step, total - sim.step)
        t0 = time.perf_counter()
        sim.run(n)
        spent = time.perf_counter() - t0
        engine_s += spent
        # aim each chunk at CHUNK_SECONDS of wall time
        if spent > 0:
            chunk = max(1, min(int(chunk * min(4.0, CHUNK_SECONDS / spent)), 1 << 22))
        if sim.step % every == 0 and writer is not None:
            t0 = time.perf_counter()
            writer.write(sim.frame(getattr(writer, "fields", None)))
            output_s += time.perf_counter() - t0
            frames += 1
        if timing is not None:
            timing(engine_s, output_s)
        elapsed = time.perf_counter() - t_start
        rate = (sim.step - step0) / elapsed if elapsed > 0 else 0.0
        eta = (total - sim.step) / rate if rate > 0 else float("inf")
        yield Progress(sim.time, duration, sim.step, rate, eta, frames, engine_s, output_s)
