"""The engines of two checkouts side by side: the drum beds of `pancoat bench`, timed in
alternating rounds on the same machine.

Each checkout runs in its own long-lived process, with its own project Python
(``CHECKOUT/.venv/bin/python``, which imports that checkout's pancoat): both prepare the
bench's bed (settle, then rotation; untimed), then take turns timing the same number of
steps on one thread, round after round, so that a change in the machine's load falls on
both.  Printed: per case, the median CPU time per round of each and their ratio, with
the quartiles of the paired ratios (this checkout / the other).  With
``--callgrind-steps N`` both then run N steps from the same saved bed under callgrind
(each checkout's benchmarks/variants.py callgrind-child): the instructions executed in
``Engine.advance``, which do not depend on the machine's load, and whether the two
trajectories end bit for bit in the same place.

    .venv/bin/python benchmarks/compare_checkouts.py ../other-checkout --shapes sphere,tablet

OMP_WAIT_POLICY=PASSIVE is set for both: an idle OpenMP thread otherwise spins, and the
waiting process would take CPU from the timed one.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

WORKER = r"""
import json, sys, time
from pancoat import bench
sim = None
for line in sys.stdin:
    cmd = json.loads(line)
    if cmd["do"] == "save":
        import numpy as np
        np.savez(cmd["path"], _omega=np.float64(sim.engine.omega), _step=np.int64(sim.engine.step),
                 **{k: np.array(v, copy=True) for k, v in sim.state.items()})
        out = {"saved": cmd["path"]}
    elif cmd["do"] == "prepare":
        sim = bench.prepare(cmd["shape"], cmd["count"], cmd["settle"], cmd["spin"], log=sys.stderr, threads=1)
        sim.engine.set_threads(1)
        sim.run(50)
        out = {"ready": True}
    else:
        t0 = time.process_time()
        sim.run(cmd["steps"])
        out = {"cpu": time.process_time() - t0}
    print(json.dumps(out), flush=True)
"""


def worker(checkout: str):
    python = os.path.join(checkout, ".venv", "bin", "python")
    env = dict(os.environ, OMP_WAIT_POLICY="PASSIVE", OMP_NUM_THREADS="1")
    return subprocess.Popen([python, "-c", WORKER], cwd=checkout, env=env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)


def ask(proc, **cmd):
    proc.stdin.write(json.dumps(cmd) + "\n")
    proc.stdin.flush()
    line = proc.stdout.readline()
    if not line:
        raise RuntimeError("a worker died (see its messages above)")
    return json.loads(line)


def callgrind(proc, shape: str, count: int, steps: int, checkouts: dict) -> dict:
    """Instructions inside Engine.advance over ``steps`` steps from the bed ``proc``
    holds now, for each checkout (label -> path), one after the other."""
    sys.path.insert(0, HERE)
    import variants                   # this checkout's, for reading callgrind's totals
    tmp = tempfile.mkdtemp(prefix="pancoat-compare-")
    try:
        state = os.path.join(tmp, "state.npz")
        ask(proc, do="save", path=state)
        from pancoat import bench
        scene = os.path.join(tmp, "scene.toml")
        with open(scene, "w") as f:
            f.write(bench.drum_scene(shape, count))
        out = {}
        for label, checkout in checkouts.items():
            spec = os.path.join(tmp, f"{label}.json")
            with open(spec, "w") as f:
                json.dump(dict(state=state, scene=scene, steps=steps, engine=None), f)
            cg = os.path.join(tmp, f"{label}.callgrind")
            print(f"  {shape}: {steps} steps of {label} under callgrind", file=sys.stderr)
            r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}",
                                "--collect-atstart=no", f"--toggle-collect={variants.ADVANCE_SYMBOL}",
                                "--dump-instr=no", os.path.join(checkout, ".venv", "bin", "python"),
                                os.path.join(checkout, "benchmarks", "variants.py"), "callgrind-child", spec],
                               cwd=checkout, capture_output=True, text=True,
                               env=dict(os.environ, OMP_WAIT_POLICY="PASSIVE", OMP_NUM_THREADS="1"))
            if r.returncode != 0:
                raise RuntimeError(f"callgrind run of {label} failed:\n{r.stderr[-2000:]}")
            info = json.loads(r.stdout.strip().splitlines()[-1])
            ir = variants.read_callgrind_total(cg)
            if info["status"] != 0 or info["particle_steps"] == 0 or ir == 0:
                raise RuntimeError(f"the callgrind run of {label} counted nothing: {info}, {ir} instructions")
            out[label] = dict(info, instructions=ir, per_particle_step=ir / max(1, info["particle_steps"]))
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("other", help="the other checkout (with its .venv set up by make setup)")
    ap.add_argument("--shapes", default="sphere,tablet")
    ap.add_argument("--count", type=int, default=1500)
    ap.add_argument("--settle", type=float, default=0.5)
    ap.add_argument("--spin", type=float, default=1.0)
    ap.add_argument("--steps", type=int, default=2000, help="steps per timed round")
    ap.add_argument("--rounds", type=int, default=11)
    ap.add_argument("--callgrind-steps", type=int, default=0, metavar="N",
                    help="also count the instructions of N steps under callgrind (0: no)")
    ap.add_argument("--json", metavar="FILE")
    a = ap.parse_args(argv)
    here, other = ROOT, os.path.abspath(a.other)
    results = {}
    for shape in a.shapes.split(","):
        procs = {"this": worker(here), "other": worker(other)}
        for p in procs.values():       # both prepare at once (one core each)
            p.stdin.write(json.dumps(dict(do="prepare", shape=shape, count=a.count, settle=a.settle,
                                          spin=a.spin)) + "\n")
            p.stdin.flush()
        for p in procs.values():
            json.loads(p.stdout.readline())
        times = {"this": [], "other": []}
        for r in range(a.rounds):
            order = ("this", "other") if r % 2 == 0 else ("other", "this")
            for name in order:
                times[name].append(ask(procs[name], do="time", steps=a.steps)["cpu"])
            print(f"  {shape} round {r + 1}/{a.rounds}: this {times['this'][-1]:.3f} s, "
                  f"other {times['other'][-1]:.3f} s", file=sys.stderr)
        if a.callgrind_steps > 0:
            results.setdefault("callgrind", {})[shape] = callgrind(procs["this"], shape, a.count,
                                                                   a.callgrind_steps, {"this": here, "other": other})
        for p in procs.values():
            p.stdin.close()
            p.wait()
        ratios = sorted(t / o for t, o in zip(times["this"], times["other"]))
        q = statistics.quantiles(ratios, n=4)
        results[shape] = dict(this=times["this"], other=times["other"], ratio_median=statistics.median(ratios),
                              ratio_quartiles=(q[0], q[2]),
                              ratio_of_minima=min(times["this"]) / min(times["other"]))
    print(f"\n{'case':<8} {'this s':>8} {'other s':>8} {'this/other':>11} {'quartiles':>15} {'of minima':>10}"
          f"   ({a.count} particles, {a.steps} steps a round, {a.rounds} rounds, one thread)")
    counted = results.pop("callgrind", {})
    for shape, r in results.items():
        print(f"{shape:<8} {statistics.median(r['this']):8.3f} {statistics.median(r['other']):8.3f} "
              f"{r['ratio_median']:11.3f} {r['ratio_quartiles'][0]:7.3f}-{r['ratio_quartiles'][1]:<7.3f} "
              f"{r['ratio_of_minima']:10.3f}")
    for shape, c in counted.items():
        print(f"{shape:<8} callgrind, {a.callgrind_steps} steps: instructions per particle-step this "
              f"{c['this']['per_particle_step']:.1f}, other {c['other']['per_particle_step']:.1f}, ratio "
              f"{c['this']['per_particle_step'] / c['other']['per_particle_step']:.4f}; final positions "
              f"{'bit-identical' if c['this']['checksum'] == c['other']['checksum'] else 'differ'}")
    results["callgrind"] = counted
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
