"""``pancoat bench --guard``: what the run-time guard costs.

The guard has two parts:

- in the engine (nogil): the deepest overlap of each step (one compare per contact) and
  its check against 10 % of the size; a speed bound per particle (a few multiplies and
  one compare, folded into the integration loop; NaN fails it too);
- in Python, after each chunk of steps: the energy-growth check (one O(N) pass).

The engine has no switch to turn its part off (a branch would cost about as much as the
compare), so this command builds, once, a variant of the engine with exactly those
statements deleted (the patches below; cached under build/guard-free/ by source hash),
and times the same prepared bed with both engines, alternating, several rounds. The
Python part is timed directly.  It needs Cython and a C compiler, as `make build` does.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from pancoat import bench_variants

#: (what, text in core/_engine.pyx, replacement): the guard's statements, deleted
GUARD_PATCHES = (
    ("pair overlap tracking",
     "        if c.depth > self.maxdepth_t[tid, 0]:\n            self.maxdepth_t[tid, 0] = c.depth\n"
     "        self.counts_t[tid, c.pair_class] += 1",
     "        self.counts_t[tid, c.pair_class] += 1"),
    ("wall overlap tracking",
     "        if c.depth > self.maxdepth_t[tid, 0]:\n            self.maxdepth_t[tid, 0] = c.depth\n"
     "        self.counts_t[tid, 3 +",
     "        self.counts_t[tid, 3 +"),
    ("clump overlap tracking",
     "        if c.depth > self.maxdepth_t[tid, 0]:\n            self.maxdepth_t[tid, 0] = c.depth\n"
     "        self.counts_t[tid, PAIR_PATCH_PATCH] += 1",
     "        self.counts_t[tid, PAIR_PATCH_PATCH] += 1"),
    ("clump wall overlap tracking",
     "            if c.depth > self.maxdepth_t[tid, 0]:\n                self.maxdepth_t[tid, 0] = c.depth\n"
     "            self.counts_t[tid, 3] += 1",
     "            self.counts_t[tid, 3] += 1"),
    ("speed bound",
     "        if not (v2 <= self.speed_limit2):\n"
     "            if self.bad_t[tid, 0] < 0:\n                self.bad_t[tid, 0] = i\n",
     ""),
    ("overlap check",
     "            md = 0.0\n            for t in range(nth):\n                if self.maxdepth_t[t, 0] > md:\n"
     "                    md = self.maxdepth_t[t, 0]\n            if not (md <= self.depth_limit):\n"
     "                self.fail_status = ST_OVERLAP\n                self.fail_value = md\n"
     "                return ST_OVERLAP\n",
     ""),
)

MODULE = "pancoat.core._engine_guard_free"
WHERE = "app/bench_guard.py GUARD_PATCHES"


def _patched_source(parts=None) -> str:
    """The engine source with the guard statements deleted (all, or those named in
    ``parts``: "pair overlap tracking", "wall overlap tracking", "speed bound", "overlap
    check")."""
    return bench_variants.patched_source(GUARD_PATCHES, parts, variant="guard-free", where=WHERE)


def build_guard_free(log=sys.stderr, parts=None) -> str:
    """Path of the guard-free engine extension, built on first use (about a minute)."""
    return bench_variants.build_variant(_patched_source(parts), "guard-free", MODULE, log=log)


def load_engine_class(path: str):
    return bench_variants.load_engine_class(path, MODULE)


def _twin(sim, engine_class):
    return bench_variants.twin(sim, engine_class)


def guard_cost(sim, steps: int, rounds: int = 31, guard_free=None, normal=None) -> dict:
    """Time ``steps`` steps per round, in chunks of steps // 10 as the runner calls them:
    the normal engine with the Python energy check after each chunk, and, if given, the
    guard-free engine without it.  Both start as fresh twins of ``sim``'s state, so they
    integrate the same trajectory bit for bit (the guard never trips here) and the
    difference is the guard alone; the end states are compared to prove it."""
    from pancoat.core.simulation import Engine
    chunk = max(1, steps // 10)

    def runner(s, python_check):
        def go():
            done = 0
            while done < steps:
                k = min(chunk, steps - done)
                if python_check:
                    s.run(k)
                else:
                    s.engine.advance(k)
                done += k
        return go

    a = _twin(sim, normal or Engine)
    b = _twin(sim, guard_free) if guard_free is not None else None
    if b is not None:
        with_guard, without = bench_variants.paired_times(runner(a, True), runner(b, False), rounds)
    else:
        with_guard, _ = bench_variants.paired_times(runner(a, True), lambda: None, rounds)
    # the Python part alone: the energy check as run() does it after every chunk
    t0 = time.process_time()
    reps = 200
    for _ in range(reps):
        sum(a.energy())
    per_check = (time.process_time() - t0) / reps
    out = dict(steps=steps, rounds=rounds, chunk=chunk, particles=sim.n, with_guard_seconds=with_guard,
               python_check_seconds=per_check,
               python_share=per_check * (steps / chunk) / float(np.min(with_guard)))
    if b is not None:
        same = all(np.array_equal(a.state[k], b.state[k]) for k in ("position", "velocity", "omega_world"))
        t = bench_variants.timing_summary(with_guard, without)
        out.update(without_guard_seconds=without, guard_share=t["share_paired_median"],
                   guard_share_quartiles=t["share_paired_quartiles"],
                   guard_share_of_minima=t["share_of_minima"], timing=t, same_trajectory=bool(same))
    return out
