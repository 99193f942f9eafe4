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

import hashlib
import importlib.machinery
import importlib.util
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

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

MODULE = "pancoat.core._engine_guard_free"


def _patched_source(parts=None) -> str:
    """The engine source with the guard statements deleted (all, or those named in
    ``parts``: "pair overlap tracking", "wall overlap tracking", "speed bound", "overlap
    check")."""
    src = open(os.path.join(ROOT, "core", "_engine.pyx")).read()
    for what, old, new in GUARD_PATCHES:
        if parts is not None and what not in parts:
            continue
        count = src.count(old)
        if count != 1:
            raise RuntimeError(f"cannot build the guard-free engine: the {what} statement is not in "
                               f"core/_engine.pyx as expected (found {count} times); update "
                               f"app/bench_guard.py GUARD_PATCHES")
        src = src.replace(old, new)
    return src


def build_guard_free(log=sys.stderr, parts=None) -> str:
    """Path of the guard-free engine extension, built on first use (about a minute)."""
    src = _patched_source(parts)
    key = hashlib.sha256(src.encode()).hexdigest()[:12]
    out = os.path.join(ROOT, "build", "guard-free", key)
    os.makedirs(out, exist_ok=True)
    for dirpath, _, files in os.walk(out):
        for f in files:
            if f.startswith("_engine_guard_free") and f.endswith(".so"):
                return os.path.join(dirpath, f)
    pyx = os.path.join(out, "_engine_guard_free.pyx")
    with open(pyx, "w") as f:
        f.write(src)
    print(f"  building the guard-free engine variant in {out} (once; about a minute)", file=log)
    code = f"""
import numpy, sys
from Cython.Build import cythonize
from setuptools import Extension, setup
omp = ["-fopenmp"]
ext = Extension({MODULE!r}, [{pyx!r}], include_dirs=[numpy.get_include()],
                extra_compile_args=["-O3", "-fno-math-errno", "-Wno-unused-function"] + omp,
                extra_link_args=omp, define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")])
setup(name="guard_free", ext_modules=cythonize([ext], language_level=3,
      include_path=[{os.path.join(ROOT, 'build', 'cython-include')!r}], quiet=True,
      compiler_directives={{"boundscheck": False, "wraparound": False, "cdivision": True,
                            "initializedcheck": False}}),
      script_args=["build_ext", "--build-lib", {out!r}, "--build-temp", {os.path.join(out, 'tmp')!r}])
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=out)
    if r.returncode != 0:
        raise RuntimeError("building the guard-free engine failed:\n" + r.stderr[-2000:])
    for dirpath, _, files in os.walk(out):
        for f in files:
            if f.startswith("_engine_guard_free") and f.endswith(".so"):
                return os.path.join(dirpath, f)
    raise RuntimeError(f"the guard-free engine was built but no .so is in {out}")


def load_engine_class(path: str):
    loader = importlib.machinery.ExtensionFileLoader(MODULE, path)
    spec = importlib.util.spec_from_file_location(MODULE, path, loader=loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod.Engine


def _twin(sim, engine_class):
    """A second engine on a copy of ``sim``'s current state (same particles, same pose,
    same speeds; contact history restarts, which changes nothing in the workload)."""
    from pancoat.core import simulation as simmod
    state = {k: np.array(v, copy=True) for k, v in sim.state.items()}
    orig = simmod.Engine
    simmod.Engine = engine_class
    try:
        twin = simmod.Simulation(sim.scene)
    finally:
        simmod.Engine = orig
    for k, v in state.items():
        twin.state[k][...] = v
    twin.engine.omega = sim.engine.omega
    twin.engine.step = sim.engine.step
    return twin


def guard_cost(sim, steps: int, rounds: int = 21, guard_free=None) -> dict:
    """Time ``steps`` steps per round, in chunks of steps // 10 as the runner calls them:
    the normal engine with the Python energy check after each chunk, and, if given, the
    guard-free engine without it.  Both start as fresh twins of ``sim``'s state, so they
    integrate the same trajectory bit for bit (the guard never trips here) and the
    difference is the guard alone; the end states are compared to prove it."""
    from pancoat.core.simulation import Engine
    chunk = max(1, steps // 10)

    def timed(s, python_check):
        # CPU time of this process, not wall time: on a shared machine the wall clock
        # also counts the time other programs held the core, which swamps a 1 % effect
        t0 = time.process_time()
        done = 0
        while done < steps:
            k = min(chunk, steps - done)
            if python_check:
                s.run(k)
            else:
                s.engine.advance(k)
            done += k
        return time.process_time() - t0

    a = _twin(sim, Engine)
    b = _twin(sim, guard_free) if guard_free is not None else None
    timed(a, True)                            # warm up: first neighbour list, caches
    if b is not None:
        timed(b, False)
    with_guard, without = [], []
    for r in range(rounds):
        # alternate which goes first, so a drift in the machine's load favours neither
        if b is not None and r % 2:
            without.append(timed(b, False))
        with_guard.append(timed(a, True))
        if b is not None and not r % 2:
            without.append(timed(b, False))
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
        # paired ratios: each round's two timings are adjacent in time, so a slow change in
        # the machine's load cancels; their median and quartiles are the estimate and its spread
        ratio = np.asarray(with_guard) / np.asarray(without)
        q1, med, q3 = np.percentile(ratio, [25, 50, 75])
        out.update(without_guard_seconds=without, guard_share=float(med - 1.0),
                   guard_share_quartiles=[float(q1 - 1.0), float(q3 - 1.0)], same_trajectory=bool(same))
    return out
