"""``pancoat bench``: particle-steps per second on the peer-benchmark drum.

1500 tablets (L1 3.2, L2 5.1, L3 8 mm, rho 1200) and 1500 equal-volume spheres
(7.56 mm) in the 29 cm x 10.5 cm drum at 6 rpm, both with the full physics (rotation,
Walton-Braun normal, Walton tangential history, moving walls).  Untimed: settle with
the drum at rest, then turn it (by default 0.3 s and 1.0 s, as the peer decks of
../shared/peer-bench prepare LIGGGHTS and Yade, so the timed bed flows as theirs does);
timed: a fixed number of steps at dt = 5e-6 s, on each thread count asked for.  Prints particle-steps/s and the tablet/sphere cost ratio.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from pancoat.core import _engine
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation

DT = 5e-6


def drum_scene(shape: str, count: int) -> str:
    part = ('shape = "tablet"\ndiameter = 0.008\ncenter_thickness = 0.0051\nedge_thickness = 0.0032'
            if shape == "tablet" else 'shape = "sphere"\ndiameter = 0.00756')
    return f"""
gravity = [0, 0, -9.81]
[run]
duration = 100.0
dt = {DT!r}
output_interval = 1.0
[material]
density = 1200.0
poisson_ratio = 0.33
friction = 0.4
wall_friction = 0.4
restitution = 0.707
loading_stiffness = 2.918e4
[particles]
{part}
count = {count}
[drum]
diameter = 0.29
width = 0.105
speed_rpm = 6.0
settle_time = 0.0   # prepare() settles and spins itself
"""


def prepare(shape: str, count: int, settle: float, spin: float, log=sys.stderr) -> Simulation:
    sim = Simulation(load_scene(drum_scene(shape, count)))
    omega = sim.engine.omega
    t0 = time.perf_counter()
    sim.engine.set_threads(os.cpu_count() or 1)     # untimed: every core (timing sets its own)
    sim.engine.omega = 0.0
    sim.run(int(round(settle / DT)))
    sim.engine.omega = omega
    sim.run(int(round(spin / DT)))
    print(f"  {shape}s: prepared ({settle:g} s settle + {spin:g} s rotation) in "
          f"{time.perf_counter() - t0:.1f} s wall", file=log)
    return sim


#: the timed steps are run in this many chunks, each timed too: their spread is the
#: measurement's own scatter on this (shared) machine, printed next to the figure
CHUNKS = 6


def time_steps(sim: Simulation, steps: int, threads: int, chunks: int = CHUNKS) -> dict:
    sim.engine.set_threads(threads)
    sim.run(50)                             # warm caches and the thread pool
    r0 = sim.engine.rebuilds
    chunks = max(1, min(chunks, steps))
    rates = []
    touching = []                           # contacts at each chunk's end (outside its timing)
    done = 0
    wall = 0.0
    for c in range(chunks):
        k = steps * (c + 1) // chunks - done
        t1 = time.perf_counter()
        sim.run(k)
        dt_wall = time.perf_counter() - t1
        wall += dt_wall
        rates.append(sim.n * k / dt_wall)
        touching.append(int(sum(sim.counts())))
        done += k
    how = sim.engine.narrow_phase_stats()      # last step: (touching, apart) x (search, bound, renewed)
    return dict(threads=threads, steps=steps, wall_seconds=wall,
                certified_touching=float(how[0, 1:].sum() / max(1, how[0].sum())),
                certified_apart=float(how[1, 1:].sum() / max(1, how[1].sum())),
                particle_steps_per_second=sim.n * steps / wall,
                chunk_particle_steps_per_second=rates,
                neighbour_rebuilds=int(sim.engine.rebuilds - r0),
                contacts=[int(c) for c in sim.counts()], pairs=int(sim.engine.npairs),
                chunk_contacts=touching, mean_contacts=float(np.mean(touching)))


#: issue 2's targets on one core (particle-steps/s): spheres as fast as LIGGGHTS 3.8 here,
#: exact tablets at half that, i.e. a tablet/sphere cost ratio of at most 2
TARGETS = dict(sphere=6e6, tablet=3e6, ratio=2.0)


def target_lines(sphere: dict | None, tablet: dict | None) -> list[str]:
    """The one-thread figures against TARGETS, each said met or not, and the cost ratio
    taken apart: how much of it is the tablets' bed holding more contacts (it does not
    dilate as the spheres' does) and how much is each contact's own cost."""
    lines = []
    for name, r in (("sphere", sphere), ("tablet", tablet)):
        if r is not None:
            x = r["particle_steps_per_second"]
            lines.append(f"{name + 's':<8} {x / 1e6:6.2f} M particle-steps/s against >= {TARGETS[name] / 1e6:g} M: "
                         f"{'met' if x >= TARGETS[name] else 'NOT met'}")
    if sphere is not None and tablet is not None:
        ratio = sphere["particle_steps_per_second"] / tablet["particle_steps_per_second"]
        more = tablet["mean_contacts"] / max(sphere["mean_contacts"], 1.0)
        lines.append(f"ratio    {ratio:6.2f} against <= {TARGETS['ratio']:g}: "
                     f"{'met' if ratio <= TARGETS['ratio'] else 'NOT met'}  "
                     f"(= {more:.2f} x the contacts ({tablet['mean_contacts']:.0f} against "
                     f"{sphere['mean_contacts']:.0f}, pair + wall) x {ratio / more:.2f} the cost of each)")
    return lines


def _callgrind(label_engines: dict, shape: str, state: dict, args) -> dict | None:
    """Instruction counts inside Engine._advance for each engine (bench_variants), or
    None when valgrind is missing or --callgrind-steps 0."""
    from pancoat import bench_variants
    steps = int(getattr(args, "callgrind_steps", 0) or 0)
    if steps <= 0:
        return None
    if not bench_variants.callgrind_available():
        print("  valgrind not found: no instruction counts (apt-get install valgrind)", file=sys.stderr)
        return None
    return bench_variants.callgrind_counts(state, drum_scene(shape, args.count), steps, label_engines,
                                           parallel=int(getattr(args, "callgrind_jobs", 1) or 1))


def _print_comparison(title: str, a_name: str, b_name: str, cost_name: str, out: dict) -> float | None:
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
    print(f"\n{title}: instructions per particle-step inside Engine._advance (callgrind, {steps} steps "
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


def _baseline(bench_variants):
    """(path and module, Engine class) of what a variant is compared with: (None, None)
    for the installed engine, or its plain build when it is profile-guided."""
    base = bench_variants.baseline_engine()
    if base is None:
        return None, None
    print("  the installed engine is profile-guided; the variants are compared with its plain "
          "build (same source and flags)", file=sys.stderr)
    return base, bench_variants.load_engine_class(*base)


def guard_report(shapes, args) -> dict:
    """The run-time guard's cost on the prepared drum beds (app/bench_guard.py)."""
    from pancoat import bench_guard, bench_variants
    so = None
    try:
        parts = [p.strip() for p in args.guard_parts.split(",")] if getattr(args, "guard_parts", None) else None
        if parts:
            known = [w for w, _, _ in bench_guard.GUARD_PATCHES]
            bad = [p for p in parts if p not in known]
            if bad:
                print(f"--guard-parts {','.join(bad)}: not a guard part (allowed: {', '.join(known)})",
                      file=sys.stderr)
                raise SystemExit(2)
            print(f"  timing the guard parts: {', '.join(parts)}", file=sys.stderr)
        so = bench_guard.build_guard_free(parts=parts)
        engine_class = bench_guard.load_engine_class(so)
        base, normal = _baseline(bench_variants)
    except RuntimeError as e:
        print(f"pancoat bench --guard: {e}", file=sys.stderr)
        engine_class = None
        base, normal = None, None
    rounds = int(getattr(args, "rounds", 31))
    out = {}
    for shape in shapes:
        sim, state = bench_variants.prepared_bed(shape, args.count, args.settle, args.spin)
        out[shape] = bench_guard.guard_cost(sim, args.steps, rounds=rounds, guard_free=engine_class,
                                            normal=normal)
        if engine_class is not None:
            out[shape]["timing"]["rounds"] = rounds
            engines = {"with guard": base, "guard-free": (so, bench_guard.MODULE)}
            out[shape]["callgrind"] = _callgrind(engines, shape, state, args)
    if engine_class is None:
        for shape, r in out.items():
            print(f"{shape}: with guard {np.median(r['with_guard_seconds']):.3f} s per round; no guard-free "
                  f"engine to compare with")
        return out
    worst_ir = _print_comparison("run-time guard cost", "with guard", "guard-free", "guard cost", out)
    print("\nthe Python energy check after each chunk (run() calls it; timed alone): "
          + ", ".join(f"{s} {100 * r['python_share']:.3f}%" for s, r in out.items()))
    wall = max(r["guard_share"] for r in out.values())
    if worst_ir is not None:
        py = max(r["python_share"] for r in out.values())
        print(f"target: under 2 % -> {'met' if worst_ir + py < 0.02 else 'NOT met'} by instruction count "
              f"(largest {100 * worst_ir:.2f} % + {100 * py:.3f} % Python); CPU time paired median largest "
              f"{100 * wall:.2f} %")
    else:
        print(f"target: under 2 % -> {'met' if wall < 0.02 else 'NOT met'} by CPU time only (largest "
              f"{100 * wall:.2f} %; run with valgrind for the load-independent count)")
    return out


def lean_report(shapes, args) -> dict:
    """A dry scene in the engine with the liquid model against the liquid-free build
    (app/bench_lean.py)."""
    from pancoat import bench_lean, bench_variants
    try:
        so = bench_lean.build_liquid_free()
    except RuntimeError as e:
        print(f"pancoat bench --lean: {e}", file=sys.stderr)
        raise SystemExit(1)
    engine_class = bench_variants.load_engine_class(so, bench_lean.MODULE)
    base, normal = _baseline(bench_variants)
    rounds = int(getattr(args, "rounds", 31))
    out = {}
    for shape in shapes:
        sim, state = bench_variants.prepared_bed(shape, args.count, args.settle, args.spin)
        out[shape] = bench_lean.lean_cost(sim, args.steps, rounds, engine_class, normal=normal)
        engines = {"normal": base, "liquid-free": (so, bench_lean.MODULE)}
        out[shape]["callgrind"] = _callgrind(engines, shape, state, args)
    _print_comparison("dry scene, engine with the liquid model vs the liquid-free build", "normal",
                      "liquid-free", "liquid cost", out)
    return out


def main(args) -> int:
    if getattr(args, "guard", False) or getattr(args, "lean", False):
        if int(getattr(args, "rounds", 31)) < 1 or int(getattr(args, "callgrind_steps", 0) or 0) < 0:
            print("pancoat bench: --rounds must be >= 1 and --callgrind-steps >= 0", file=sys.stderr)
            return 2
        shapes = [s for s in str(getattr(args, "shapes", "sphere,tablet")).split(",") if s]
        res = {}
        if getattr(args, "guard", False):
            res["guard"] = guard_report(shapes, args)
        if getattr(args, "lean", False):
            res["lean"] = lean_report(shapes, args)
        if getattr(args, "json", None):
            # --guard alone keeps its file layout (shape -> figures); both: {"guard", "lean"}
            with open(args.json, "w") as f:
                json.dump(res if len(res) > 1 else next(iter(res.values())), f, indent=1)
        return 0
    threads = [int(t) for t in str(args.threads).split(",") if t]
    print(f"pancoat bench: {args.count} particles, 29 cm x 10.5 cm drum, 6 rpm, dt = {DT:g} s, "
          f"{args.steps} timed steps per case; cpus here: {os.cpu_count()}; core built for "
          f"{_engine.INSTRUCTION_SET}{', profile-guided' if _engine.PGO == 'use' else ''}", file=sys.stderr)
    shapes = [s for s in str(getattr(args, "shapes", "sphere,tablet")).split(",") if s]
    results = {}
    for shape in shapes:
        sim = prepare(shape, args.count, args.settle, args.spin)
        results[shape] = [time_steps(sim, args.steps, t) for t in threads]
    print(f"\n{'case':<8} {'threads':>7} {'wall s':>8} {'particle-steps/s':>17} {f'{CHUNKS} chunks: min - max':>21}"
          f" {'contacts (pp / wall)':>22} {'pairs':>6} {'rebuilds':>8}")
    for shape in shapes:
        for r in results[shape]:
            c = r["contacts"]
            pp = sum(c[:-2]) if shape == "tablet" else c[0]
            pw = sum(c[-2:]) if shape == "tablet" else c[1]
            lo, hi = min(r["chunk_particle_steps_per_second"]), max(r["chunk_particle_steps_per_second"])
            print(f"{shape:<8} {r['threads']:>7} {r['wall_seconds']:8.2f} {r['particle_steps_per_second']:17.3e}"
                  f" {lo:10.3e} - {hi:<9.3e} {pp:>12d} / {pw:<8d} {r['pairs']:>6d} {r['neighbour_rebuilds']:>8d}")
    for r in results.get("tablet", [])[:1]:
        print(f"\ntablet pairs answered without a candidate search in the last step (certificate, "
              f"core/contact/_tablet.pxd): {100 * r['certified_touching']:.0f}% of touching, "
              f"{100 * r['certified_apart']:.0f}% of close but apart")
    print()
    for a, b in zip(results.get("tablet", []), results.get("sphere", [])):
        ratio = b["particle_steps_per_second"] / a["particle_steps_per_second"]
        # the ratio's range from the chunks' extremes (fastest spheres over slowest tablets
        # and the other way round): what the machine's scatter allows it to be
        lo = min(b["chunk_particle_steps_per_second"]) / max(a["chunk_particle_steps_per_second"])
        hi = max(b["chunk_particle_steps_per_second"]) / min(a["chunk_particle_steps_per_second"])
        print(f"tablet/sphere cost ratio on {a['threads']} thread(s): {ratio:.2f}  (chunks: {lo:.2f} - {hi:.2f}; "
              f"dissertation: ~60; target <= 2)")
    one = {shape: next((r for r in results.get(shape, []) if r["threads"] == 1), None) for shape in ("sphere", "tablet")}
    if any(one.values()):
        print("\ntargets (one thread; issue 2)"
              + (":" if args.count == 1500 else f", which are for 1500 particles (this run: {args.count}):"))
        for line in target_lines(one["sphere"], one["tablet"]):
            print("  " + line)
    print("\npeer figures on this machine (../shared/peer-bench, dt 2e-6, 1 core): LIGGGHTS spheres 6.5e6, "
          "Yade spheres 1.4e6, Yade 10-sphere clumps 8.5e4 particle-steps/s")
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return 0
