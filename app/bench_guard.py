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
     "        if c.depth > self.maxdepth_t[tid]:\n            self.maxdepth_t[tid] = c.depth\n"
     "        self.counts_t[tid, c.pair_class] += 1",
     "        self.counts_t[tid, c.pair_class] += 1"),
    ("wall overlap tracking",
     "            if c.depth > self.maxdepth_t[tid]:\n                self.maxdepth_t[tid] = c.depth\n"
     "            self.counts_t[tid, 3 +",
     "            self.counts_t[tid, 3 +"),
    ("speed bound",
     "        v2 = self.vel[i, 0] * self.vel[i, 0] + self.vel[i, 1] * self.vel[i, 1] \\\n"
     "            + self.vel[i, 2] * self.vel[i, 2] + w2 * self.bound_radius * self.bound_radius\n"
     "        if not (v2 <= self.speed_limit2):\n            if self.bad_t[tid] < 0:\n"
     "                self.bad_t[tid] = i\n",
     ""),
    ("overlap check",
     "            md = 0.0\n            for t in range(nth):\n                if self.maxdepth_t[t] > md:\n"
     "                    md = self.maxdepth_t[t]\n            if not (md <= self.depth_limit):\n"
     "                self.fail_status = ST_OVERLAP\n                self.fail_value = md\n"
     "                return ST_OVERLAP\n",
     ""),
)

#: a proposed cheaper form of the speed bound (not in the engine yet; `pancoat bench
#: --guard --guard-cheaper` counts it): the leapfrog returns |v|^2 from the registers it
#: just stored, instead of _after_move reloading vel[i] through the memoryview (which
#: the compiler must do: with -fno-strict-aliasing any double* store may alias it).
#: Same arithmetic, same trajectory.  Once the engine has it, these stop matching and
#: the option fails loudly: delete them then.
CHEAPER_GUARD_PATCHES = (
    ("leapfrog returns |v|^2",
     "    cdef inline void _leapfrog(self, int i, const double* o) noexcept nogil:\n"
     '        """Eq. 2.3-2.4: v(n+1/2) = v(n-1/2) + (g + F/m) dt, x(n+1) = x(n) + v(n+1/2) dt."""\n'
     "        cdef double dt = self.dt, im = self.inv_mass[i]\n"
     "        cdef double* v = &self.vel[i, 0]\n        cdef double* x = &self.pos[i, 0]\n"
     "        v[0] += (self.gravity[0] + o[0] * im) * dt\n"
     "        v[1] += (self.gravity[1] + o[1] * im) * dt\n"
     "        v[2] += (self.gravity[2] + o[2] * im) * dt\n"
     "        x[0] += v[0] * dt\n        x[1] += v[1] * dt\n        x[2] += v[2] * dt\n",
     "    cdef inline double _leapfrog(self, int i, const double* o) noexcept nogil:\n"
     '        """Eq. 2.3-2.4: v(n+1/2) = v(n-1/2) + (g + F/m) dt, x(n+1) = x(n) + v(n+1/2) dt.\n'
     "        Returns |v(n+1/2)|^2 for the guard's speed bound, from registers.\"\"\"\n"
     "        cdef double dt = self.dt, im = self.inv_mass[i], vx, vy, vz\n"
     "        cdef double* v = &self.vel[i, 0]\n        cdef double* x = &self.pos[i, 0]\n"
     "        vx = v[0] + (self.gravity[0] + o[0] * im) * dt\n"
     "        vy = v[1] + (self.gravity[1] + o[1] * im) * dt\n"
     "        vz = v[2] + (self.gravity[2] + o[2] * im) * dt\n"
     "        v[0] = vx; v[1] = vy; v[2] = vz\n"
     "        x[0] += vx * dt\n        x[1] += vy * dt\n        x[2] += vz * dt\n"
     "        return vx * vx + vy * vy + vz * vz\n"),
    ("speed bound takes |v|^2",
     "    cdef inline void _after_move(self, int i, int tid, double w2) noexcept nogil:\n",
     "    cdef inline void _after_move(self, int i, int tid, double v2, double w2) noexcept nogil:\n"),
    ("speed bound without the reload",
     "        cdef double v2, dx, dy, dz, dd\n"
     "        v2 = self.vel[i, 0] * self.vel[i, 0] + self.vel[i, 1] * self.vel[i, 1] \\\n"
     "            + self.vel[i, 2] * self.vel[i, 2] + w2 * self.bound_radius * self.bound_radius\n"
     "        if not (v2 <= self.speed_limit2):\n",
     "        cdef double dx, dy, dz, dd\n"
     "        if not (v2 + w2 * self.bound_radius * self.bound_radius <= self.speed_limit2):\n"),
    ("tablet integration passes |v|^2",
     "        cdef double Ix, Iy, Iz, gx, gy, gz\n",
     "        cdef double Ix, Iy, Iz, gx, gy, gz, v2\n"),
    ("tablet leapfrog call",
     "        self._leapfrog(i, o)\n        # torque into the body frame",
     "        v2 = self._leapfrog(i, o)\n        # torque into the body frame"),
    ("tablet speed bound call",
     "        self._after_move(i, tid, wx * wx + wy * wy + wz * wz)\n\n"
     "    cdef void _integrate_sphere(",
     "        self._after_move(i, tid, v2, wx * wx + wy * wy + wz * wz)\n\n"
     "    cdef void _integrate_sphere("),
    ("sphere integration passes |v|^2",
     "        cdef double wx, wy, wz\n        cdef double* w = &self.omw[i, 0]\n",
     "        cdef double wx, wy, wz, v2\n        cdef double* w = &self.omw[i, 0]\n"),
    ("sphere leapfrog call",
     "        self._leapfrog(i, o)\n        wx = w[0] + o[3] * ii\n",
     "        v2 = self._leapfrog(i, o)\n        wx = w[0] + o[3] * ii\n"),
    ("sphere speed bound call",
     "        turn_quaternion(&self.quat[i, 0], wx, wy, wz, dt, False)\n"
     "        self._after_move(i, tid, wx * wx + wy * wy + wz * wz)\n",
     "        turn_quaternion(&self.quat[i, 0], wx, wy, wz, dt, False)\n"
     "        self._after_move(i, tid, v2, wx * wx + wy * wy + wz * wz)\n"),
)
CHEAPER_MODULE = "pancoat.core._engine_guard_cheaper"


def build_cheaper_guard(log=sys.stderr) -> str:
    """The engine with CHEAPER_GUARD_PATCHES (the proposal), built on first use."""
    src = bench_variants.patched_source(CHEAPER_GUARD_PATCHES, variant="cheaper-guard",
                                        where="app/bench_guard.py CHEAPER_GUARD_PATCHES")
    return bench_variants.build_variant(src, "guard-cheaper", CHEAPER_MODULE, log=log)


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


def guard_cost(sim, steps: int, rounds: int = 31, guard_free=None) -> dict:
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

    a = _twin(sim, Engine)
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
