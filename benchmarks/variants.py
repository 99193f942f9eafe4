"""Engine variants built with compile-time options, and how to compare them.

benchmarks/guard.py and benchmarks/lean.py each answer "what does this code cost?" by
building, once, the engine with exactly that code compiled out (setup.py's
PANCOAT_VARIANT: the macros of core/_engine.pyx set to 0; packaging/build_core.py
``build_variant``, cached under build/variants/) and running the same prepared bed with
both engines.  This module holds what the two share:

- `variant_engine`: the Engine class of a variant build;
- `baseline`: what a variant is compared with (the installed engine, or its plain build
  when the installed one is profile-guided);
- `paired_times` / `timing_summary`: CPU time of the two engines in alternating rounds;
- `callgrind_counts`: instructions executed inside `Engine.advance` (callgrind,
  toggled on that one function), which do not depend on the machine's load;
- `prepared_bed`: the settled and turning drum bed, cached under build/bench-beds/ by
  the scene, the preparation and the engine build, because preparing it costs minutes;
- `comparison_args` / `print_comparison`: the options and the tables both drivers share.

Run from the repository root with the project's Python (``.venv/bin/python``), after
``make build``; nothing here is part of the installed package.
"""
from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

#: callgrind collects only inside this function, the C wrapper of the Python method
#: Engine.advance (and what it calls: the stage loop, the OpenMP regions, the kernels).
#: Not Engine._advance itself: the C compiler may inline it into the wrapper, and then
#: nothing calls its symbol.  The pattern matches no ``._omp_fn.N`` child, whose
#: entering would toggle collection off again.
ADVANCE_SYMBOL = "__pyx_pw_*_engine*Engine_*advance"


def build_core():
    """packaging/build_core.py as a module (it builds the variants)."""
    spec = importlib.util.spec_from_file_location("pancoat_build_core",
                                                  os.path.join(ROOT, "packaging", "build_core.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def variant_engine(variant: str, log=sys.stderr, opt: str = "-O3"):
    """((path, module), Engine class) of the engine built with PANCOAT_VARIANT=variant
    (at -O3, as the product, unless ``opt`` says otherwise: only for behaviour tests)."""
    bc = build_core()
    path, module = bc.build_variant(variant, log=log, opt=opt)
    return (path, module), bc.load_engine_class(path, module)


def baseline(log=sys.stderr):
    """((path, module) or None, Engine class or None) of what a variant is compared with:
    (None, None) for the installed engine, or its plain build when that one is
    profile-guided (make's build): the variants are plain builds, so against a
    profile-guided engine they would be charged with the profile's layout too."""
    from pancoat.core import _engine
    if _engine.PGO != "use":
        return None, None
    print("  the installed engine is profile-guided; the variants are compared with its plain "
          "build (same source and flags)", file=log)
    return variant_engine("plain", log=log)


# ---------------------------------------------------------------------- the bed
def twin(sim, engine_class=None, state=None):
    """A second simulation of ``sim``'s scene (or of the scene ``sim``) with ``engine_class`` (default the
    installed engine) on a copy of ``sim``'s current state, or of ``state`` (same
    particles, pose, speeds; the contact history restarts, which changes nothing in the
    workload), on one thread."""
    from pancoat.core import simulation as simmod
    state = state if state is not None else dict(
        {k: np.array(v, copy=True) for k, v in sim.state.items()},
        _omega=sim.engine.omega, _step=sim.engine.step)
    orig = simmod.Engine
    if engine_class is not None:
        simmod.Engine = engine_class
    try:
        t = simmod.Simulation(sim.scene if hasattr(sim, "scene") else sim)
    finally:
        simmod.Engine = orig
    for k, v in state.items():
        if not k.startswith("_"):
            t.state[k][...] = v
    t.engine.omega = float(state["_omega"])
    t.engine.step = int(state["_step"])
    t.engine.set_threads(1)
    return t


def _engine_so_hash() -> str:
    from pancoat.core import _engine
    with open(_engine.__file__, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:12]


def prepared_bed(shape: str, count: int, settle: float, spin: float, log=sys.stderr):
    """The bench's drum bed after ``settle`` s at rest and ``spin`` s turning
    (pancoat.bench.prepare), from build/bench-beds/ when this engine build prepared it
    before.  Returns (simulation, state dict with _omega and _step)."""
    from pancoat import bench
    from pancoat.core.scene import load_scene
    text = bench.drum_scene(shape, count)
    key = hashlib.sha256(f"{text}|{settle!r}|{spin!r}|{_engine_so_hash()}".encode()).hexdigest()[:12]
    path = os.path.join(ROOT, "build", "bench-beds", f"{shape}-{count}-{key}.npz")
    if os.path.exists(path):
        with np.load(path) as z:
            state = {k: z[k] for k in z.files}
        sim = twin(load_scene(text), None, state)
        print(f"  {shape}s: prepared bed from {os.path.relpath(path, ROOT)}", file=log)
        return sim, state
    sim = bench.prepare(shape, count, settle, spin, log=log)
    sim.engine.set_threads(1)
    state = dict({k: np.array(v, copy=True) for k, v in sim.state.items()},
                 _omega=np.float64(sim.engine.omega), _step=np.int64(sim.engine.step))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez(path + ".tmp.npz", **state)
    os.replace(path + ".tmp.npz", path)
    return sim, state


# ---------------------------------------------------------------------- wall (CPU) time
def paired_times(run_a, run_b, rounds: int):
    """CPU seconds of ``run_a()`` and ``run_b()`` in ``rounds`` rounds, back to back,
    the order alternating so a drift in the machine's load favours neither.  CPU time
    of this process, not wall time: on a shared machine the wall clock also counts the
    time other programs held the core."""
    def timed(f):
        t0 = time.process_time()
        f()
        return time.process_time() - t0
    run_a()                                  # warm up: first neighbour list, caches
    run_b()
    ta, tb = [], []
    for r in range(rounds):
        if r % 2:
            tb.append(timed(run_b))
        ta.append(timed(run_a))
        if not r % 2:
            tb.append(timed(run_b))
    return ta, tb


def timing_summary(ta, tb) -> dict:
    """The share a costs over b, two ways: the median and quartiles of the paired ratios
    (adjacent in time, so slow load changes cancel), and the ratio of the minima (each
    engine's least disturbed round)."""
    ta, tb = np.asarray(ta, float), np.asarray(tb, float)
    q1, med, q3 = np.percentile(ta / tb, [25, 50, 75])
    return dict(a_min=float(ta.min()), a_median=float(np.median(ta)),
                b_min=float(tb.min()), b_median=float(np.median(tb)),
                share_paired_median=float(med - 1.0), share_paired_quartiles=[float(q1 - 1.0), float(q3 - 1.0)],
                share_of_minima=float(ta.min() / tb.min() - 1.0))


# ---------------------------------------------------------------------- instruction counts
def callgrind_available() -> bool:
    return shutil.which("valgrind") is not None


def callgrind_counts(sim_state, scene_text: str, steps: int, engines: dict, log=sys.stderr,
                     parallel: int = 1, keep_dir: str | None = None, extra_args=()) -> dict:
    """Instructions executed inside Engine.advance over ``steps`` steps from the
    prepared bed ``sim_state``, for each engine in ``engines`` (label -> (path of the
    .so, module name), or None for the installed engine), each in its own process under
    ``valgrind --tool=callgrind --collect-atstart=no --toggle-collect=ADVANCE_SYMBOL``.
    Instruction counts do not depend on the machine's load; one run per engine is the
    whole measurement.  Returns label -> dict(instructions, particle_steps, per_particle_step,
    checksum of the final positions, status).  ``keep_dir``: copy the callgrind output
    files there (<label>.callgrind, for callgrind_annotate).  ``extra_args``: more
    valgrind options (e.g. --cache-sim=yes --branch-sim=yes)."""
    tmp = tempfile.mkdtemp(prefix="pancoat-callgrind-")
    try:
        np.savez(os.path.join(tmp, "state.npz"), **sim_state)
        with open(os.path.join(tmp, "scene.toml"), "w") as f:
            f.write(scene_text)
        procs = {}
        for idx, (label, eng) in enumerate(engines.items()):
            spec = dict(state=os.path.join(tmp, "state.npz"), scene=os.path.join(tmp, "scene.toml"),
                        steps=steps, engine=list(eng) if eng else None)
            sp = os.path.join(tmp, f"engine{idx}.json")      # labels may hold any character
            with open(sp, "w") as f:
                json.dump(spec, f)
            out = os.path.join(tmp, f"engine{idx}.callgrind")
            cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--collect-atstart=no",
                   f"--toggle-collect={ADVANCE_SYMBOL}", "--dump-instr=no", *extra_args,
                   sys.executable, os.path.abspath(__file__), "callgrind-child", sp]
            procs[label] = (cmd, out)
        results = {}
        labels = list(procs)
        print(f"  callgrind: {steps} steps with each of {', '.join(labels)} "
              f"(about 50x slower than native)", file=log)
        for i in range(0, len(labels), max(1, parallel)):
            batch = labels[i:i + max(1, parallel)]
            running = {lb: subprocess.Popen(procs[lb][0], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                            text=True) for lb in batch}
            for lb, p in running.items():
                so, se = p.communicate()
                if p.returncode != 0:
                    raise RuntimeError(f"callgrind run of {lb} failed:\n{se[-2000:]}")
                info = json.loads(so.strip().splitlines()[-1])
                ir = read_callgrind_total(procs[lb][1])
                info.update(instructions=ir, per_particle_step=ir / max(1, info["particle_steps"]))
                results[lb] = info
                if keep_dir:
                    os.makedirs(keep_dir, exist_ok=True)
                    safe = re.sub(r"[^\w.-]+", "_", lb)
                    shutil.copy(procs[lb][1], os.path.join(keep_dir, f"{safe}.callgrind"))
        return results
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def read_callgrind_total(path: str) -> int:
    """Total Ir of a callgrind output file (its ``summary:`` or ``totals:`` line)."""
    with open(path) as f:
        text = f.read()
    m = re.search(r"^(?:summary|totals):\s+(\d+)", text, re.M)
    if not m:
        raise RuntimeError(f"no summary line in {path}")
    return int(m.group(1))


def _callgrind_child(spec_path: str) -> int:
    """Runs inside valgrind: build the bed, advance, print what was done as JSON."""
    with open(spec_path) as f:
        spec = json.load(f)
    from pancoat.core.scene import load_scene
    with open(spec["scene"]) as f:
        scene = load_scene(f.read())
    with np.load(spec["state"]) as z:
        state = {k: z[k] for k in z.files}
    cls = build_core().load_engine_class(*spec["engine"]) if spec["engine"] else None
    sim = twin(scene, cls, state)
    r0 = sim.engine.rebuilds
    status, done = sim.engine.advance(int(spec["steps"]))
    pos = np.ascontiguousarray(sim.state["position"])
    print(json.dumps(dict(status=int(status), steps=int(done), particle_steps=int(done) * sim.n,
                          rebuilds=int(sim.engine.rebuilds - r0),
                          checksum=hashlib.sha256(pos.tobytes()).hexdigest()[:16])))
    return 0


# ---------------------------------------------------------------------- the drivers' shared part
def comparison_args(description: str) -> argparse.ArgumentParser:
    """The options of benchmarks/guard.py and benchmarks/lean.py (the bed is
    pancoat bench's drum)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--steps", type=int, default=2000, help="timed steps per round")
    ap.add_argument("--settle", type=float, default=0.3, help="untimed settling time [s]")
    ap.add_argument("--spin", type=float, default=1.0, help="untimed rotation before timing [s]")
    ap.add_argument("--count", type=int, default=1500)
    ap.add_argument("--shapes", default="sphere,tablet", help="which beds to time")
    ap.add_argument("--rounds", type=int, default=31, help="alternating timing rounds (default 31)")
    ap.add_argument("--callgrind-steps", type=int, default=300, metavar="N",
                    help="steps counted under callgrind per engine (0: no instruction counts)")
    ap.add_argument("--callgrind-jobs", type=int, default=1, metavar="J", help="callgrind runs at once")
    ap.add_argument("--json", metavar="FILE", help="also write the figures to FILE")
    return ap


def check_args(ap: argparse.ArgumentParser, args) -> list[str]:
    """The shapes asked for; exits 2 (argparse) on bad counts."""
    if args.rounds < 1 or args.callgrind_steps < 0:
        ap.error("--rounds must be >= 1 and --callgrind-steps >= 0")
    return [s for s in args.shapes.split(",") if s]


def callgrind_for(engines: dict, shape: str, state: dict, args, log=sys.stderr) -> dict | None:
    """Instruction counts inside Engine.advance for each engine (label -> (path,
    module) or None for the installed one), or None when valgrind is missing or
    --callgrind-steps 0."""
    from pancoat import bench
    if args.callgrind_steps <= 0:
        return None
    if not callgrind_available():
        print("  valgrind not found: no instruction counts (apt-get install valgrind)", file=log)
        return None
    return callgrind_counts(state, bench.drum_scene(shape, args.count), args.callgrind_steps, engines,
                            parallel=args.callgrind_jobs)


def print_comparison(title: str, a_name: str, b_name: str, cost_name: str, out: dict) -> float | None:
    """The two tables of a variant comparison: CPU time and instructions per particle-step.
    Returns the largest instruction share (None without counts)."""
    r0 = next(iter(out.values()))
    print(f"\n{title}: CPU seconds per round of {r0['steps']} steps, {r0['rounds']} rounds, the two engines "
          f"back to back in alternating order, 1 thread (the machine may be shared):")
    print(f"{'case':<8} {a_name + ' min/median s':>22} {b_name + ' min/median s':>24} "
          f"{cost_name + ' paired median [quartiles]':>36} {'of minima':>9}  same trajectory")
    for shape, r in out.items():
        t = r["timing"]
        q = t["share_paired_quartiles"]
        print(f"{shape:<8} {t['a_min']:>11.3f} / {t['a_median']:<8.3f} {t['b_min']:>13.3f} / {t['b_median']:<8.3f} "
              f"{100 * t['share_paired_median']:>18.2f}% [{100 * q[0]:+6.2f}, {100 * q[1]:+6.2f}]% "
              f"{100 * t['share_of_minima']:>8.2f}%  {r['same_trajectory']}")
    counted = {s: r["callgrind"] for s, r in out.items() if r.get("callgrind")}
    if not counted:
        return None
    worst = None
    c0 = next(iter(counted.values()))
    steps = next(iter(c0.values()))["steps"]
    print(f"\n{title}: instructions per particle-step inside Engine.advance (callgrind, {steps} steps "
          f"from the same bed; load-independent, one run is the measurement):")
    print(f"{'case':<8} {a_name:>14} {b_name:>14} {cost_name:>12}  same end state  rebuilds")
    for shape, c in counted.items():
        a, b = c[a_name], c[b_name]
        share = a["instructions"] / b["instructions"] - 1.0
        worst = share if worst is None else max(worst, share)
        out[shape]["instruction_share"] = share
        print(f"{shape:<8} {a['per_particle_step']:>14.1f} {b['per_particle_step']:>14.1f} {100 * share:>11.2f}%  "
              f"{str(a['checksum'] == b['checksum']):<14}  {a['rebuilds']}/{b['rebuilds']}")
    return worst


def write_json(path: str | None, res: dict) -> None:
    if path:
        with open(path, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "callgrind-child":
        raise SystemExit(_callgrind_child(sys.argv[2]))
    raise SystemExit("usage: python benchmarks/variants.py callgrind-child SPEC.json")
