"""``pancoat bench``: particle-steps per second on the peer-benchmark drum.

1500 tablets (L1 3.2, L2 5.1, L3 8 mm, rho 1200) and 1500 equal-volume spheres
(7.56 mm) in the 29 cm x 10.5 cm drum at 6 rpm, both with the full physics (rotation,
Walton-Braun normal, Walton tangential history, moving walls).  Untimed: settle with
the drum at rest, then turn it (by default 0.3 s and 1.0 s, as the LIGGGHTS and Yade
decks of the same drum prepare theirs, so the timed bed flows as theirs does); timed: a
fixed number of steps at dt = 5e-6 s, on each thread count asked for.  Prints
particle-steps/s and the tablet/sphere cost ratio, taken apart into contacts x cost per
contact.  It prints no other code's figures: the side-by-side run of LIGGGHTS and Yade
on the same machine is in the source repository (benchmarks/peers).
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from pancoat.console import EXIT_INPUT
from pancoat.core import _engine
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation

DT = 5e-6


#: the [particles] of each case: the 8 mm bi-convex tablet, and the sphere and the capsule
#: (5.6 x 11.1 mm) of its volume
PARTICLES = {
    "tablet": 'shape = "tablet"\ndiameter = 0.008\ncenter_thickness = 0.0051\nedge_thickness = 0.0032',
    "sphere": 'shape = "sphere"\ndiameter = 0.00756',
    "capsule": 'shape = "capsule"\ndiameter = 0.0056\nlength = 0.0111',
}


#: --walls: what bounds the drum
WALLS = ("analytic", "mesh", "baffles")
#: the 240-triangle 60-gon the LIGGGHTS and Yade decks of this drum use, in pancoat's frame (axis y)
MESH_DRUM = "drum60_d290_w105.stl"


def _walls_text(walls: str) -> str:
    if walls == "mesh":
        from importlib.resources import files
        path = files("pancoat.resources") / "scenes" / MESH_DRUM
        return f'walls = "mesh"\n[[mesh]]\nfile = "{os.fspath(path)}"\n'
    if walls == "baffles":
        return "[drum.baffles]\ncount = 4\nheight = 0.02\nthickness = 0.004\n"
    return ""


def drum_scene(shape: str, count: int, walls: str = "analytic") -> str:
    part = PARTICLES[shape]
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
""" + _walls_text(walls)


#: --spray: two flat-fan guns 8 cm above the bed, a quarter of the width from each end
#: wall, spraying from the end of the untimed preparation; the auto rays are those of a
#: SPRAY_DURATION spray
SPRAY_DURATION = 20.0
SPRAY_GUNS = "".join(f"""
[[spray]]
gun_to_bed = 0.08
axial_position = {y!r}
pattern = "fan"
half_angles_deg = [30, 8]
rate = 6.7e-4
solids_fraction = 0.15
start = {{start!r}}
""" for y in (-0.02625, 0.02625))


def spray_scene(count: int, start: float) -> str:
    """The tablet drum with the two guns of SPRAY_GUNS, starting at ``start`` [s]."""
    text = drum_scene("tablet", count).replace("duration = 100.0", f"duration = {SPRAY_DURATION!r}")
    return text + SPRAY_GUNS.replace("{start!r}", repr(float(start)))


def prepare(shape: str, count: int, settle: float, spin: float, log=sys.stderr,
            threads: int | None = None, text: str | None = None, walls: str = "analytic") -> Simulation:
    sim = Simulation(load_scene(text or drum_scene(shape, count, walls)))
    omega = sim.engine.omega
    t0 = time.perf_counter()
    # untimed: every core by default (timing sets its own)
    sim.engine.set_threads(threads or os.cpu_count() or 1)
    sim.engine.omega = 0.0
    sim.run(int(round(settle / DT)))
    sim.engine.omega = omega
    sim.run(int(round(spin / DT)))
    print(f"  {shape}s{'' if walls == 'analytic' else ', ' + walls}: prepared ({settle:g} s settle + {spin:g} s rotation) in "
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
                contacts=[int(c) for c in sim.counts()], columns=list(sim.count_columns),
                pairs=int(sim.engine.npairs),
                chunk_contacts=touching, mean_contacts=float(np.mean(touching)))


def time_spray(sim: Simulation, steps: int, threads: int, pairs: int = 2 * CHUNKS) -> dict:
    """Steps with and without the spray's casts, in ``pairs`` pairs of chunks of whole
    cast intervals on the same bed, the order within a pair alternating (so that neither
    half always runs first): the casts' share of the step time.  ``cast_share`` is the
    casts' own wall time over the steps' without them."""
    sim.engine.set_threads(threads)
    coater = sim.coater
    every = coater.cast_every
    k = max(every, (steps // (2 * pairs)) // every * every)
    sim.run(k)                               # warm: the first casts place the guns
    with_s, without_s, extra = [], [], []
    for p in range(pairs):
        for spraying in ((True, False) if p % 2 == 0 else (False, True)):
            if spraying:
                c0 = coater.cast_seconds
                t1 = time.perf_counter()
                sim.run(k)
                with_s.append(time.perf_counter() - t1)
                extra.append(coater.cast_seconds - c0)
            else:
                sim.coater = None
                try:
                    t1 = time.perf_counter()
                    sim.run(k)
                    without_s.append(time.perf_counter() - t1)
                finally:
                    sim.coater = coater
    share = [a / b - 1.0 for a, b in zip(with_s, without_s)]
    return dict(threads=threads, steps_per_chunk=k, cast_every=every, rays=list(coater.rays),
                interval=coater.interval, casts=coater.casts, with_seconds=with_s, without_seconds=without_s,
                cast_seconds=extra, overhead=float(sum(with_s) / sum(without_s) - 1.0),
                overhead_median=float(np.median(share)), overhead_chunks=share,
                cast_share=float(sum(extra) / sum(without_s)))


def spray_main(args, threads) -> int:
    prep = args.settle + args.spin
    print(f"pancoat bench --spray: {args.count} tablets, 29 cm x 10.5 cm drum, 6 rpm, dt = {DT:g} s, two fan guns "
          f"at the auto settings of a {SPRAY_DURATION:g} s spray; cpus here: {os.cpu_count()}; core built for "
          f"{_engine.INSTRUCTION_SET}{', profile-guided' if _engine.PGO == 'use' else ''}", file=sys.stderr)
    sim = prepare("tablet", args.count, args.settle, args.spin, text=spray_scene(args.count, prep))
    c = sim.coater
    print(f"  casts every {c.cast_every} steps ({c.interval * 1e3:.3g} ms), {' + '.join(map(str, c.rays))} rays per "
          f"cast, {c.layout.n_bins} map bins", file=sys.stderr)
    results = [time_spray(sim, args.steps, t) for t in threads]
    print(f"\n{'threads':>7} {'steps':>7} {'with spray s':>13} {'without s':>10} {'spray adds':>11} "
          f"{'pairs: median (min - max)':>26} {'in casts':>9}")
    for r in results:
        lo, hi = min(r["overhead_chunks"]), max(r["overhead_chunks"])
        print(f"{r['threads']:>7} {r['steps_per_chunk'] * len(r['with_seconds']):>7} {sum(r['with_seconds']):13.2f} "
              f"{sum(r['without_seconds']):10.2f} {100 * r['overhead']:10.1f}% {100 * r['overhead_median']:9.1f}% "
              f"({100 * lo:.1f} - {100 * hi:.1f}%) {100 * r['cast_share']:8.1f}%")
    print("\nspray adds: the steps' wall time with the casts over the same number without, summed over the "
          "pairs; in casts: the casts' own wall time (ray draws, tracing, deposition, the surface fit) over the "
          "steps' without them")
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return 0


def walls_main(args, threads, shapes, walls) -> int:
    """--walls: each shape in each drum; the cost of a particle-step against the first."""
    print(f"pancoat bench --walls {','.join(walls)}: {args.count} particles, 29 cm x 10.5 cm drum, 6 rpm, "
          f"dt = {DT:g} s, {args.steps} timed steps per case; cpus here: {os.cpu_count()}; core built for "
          f"{_engine.INSTRUCTION_SET}{', profile-guided' if _engine.PGO == 'use' else ''}", file=sys.stderr)
    results = {}
    for shape in shapes:
        for w in walls:
            sim = prepare(shape, args.count, args.settle, args.spin, walls=w)
            results[(shape, w)] = [time_steps(sim, args.steps, t) for t in threads]
            results[(shape, w)][0]["triangles"] = int(sim.engine.ntri)
    print(f"\n{'case':<8} {'walls':<9} {'triangles':>9} {'threads':>7} {'particle-steps/s':>17} "
          f"{f'{CHUNKS} chunks: min - max':>21} {'wall contacts':>13} {'cost':>6}")
    for shape in shapes:
        for w in walls:
            for k, r in enumerate(results[(shape, w)]):
                base = results[(shape, walls[0])][k]["particle_steps_per_second"]
                lo, hi = min(r["chunk_particle_steps_per_second"]), max(r["chunk_particle_steps_per_second"])
                pw = sum(c for c, name in zip(r["contacts"], r["columns"]) if name.startswith("particle-wall"))
                print(f"{shape:<8} {w:<9} {results[(shape, w)][0]['triangles']:>9d} {r['threads']:>7} "
                      f"{r['particle_steps_per_second']:17.3e} {lo:10.3e} - {hi:<9.3e} {pw:>13d} "
                      f"{base / r['particle_steps_per_second']:5.2f}x")
    print(f"\ncost: wall time per particle-step against the {walls[0]} drum's, same shape and thread count "
          "(the chunks' spread is this machine's scatter)")
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump({f"{s}/{w}": r for (s, w), r in results.items()}, f, indent=1)
    return 0


def ratio_line(sphere: dict, tablet: dict) -> str:
    """The tablet/sphere cost ratio taken apart: how much of it is the tablets' bed
    holding more contacts (it does not dilate as the spheres' does) and how much is each
    contact's own cost."""
    ratio = sphere["particle_steps_per_second"] / tablet["particle_steps_per_second"]
    more = max(tablet["mean_contacts"], 1.0) / max(sphere["mean_contacts"], 1.0)
    return (f"{ratio:.2f} = {more:.2f} x the contacts ({tablet['mean_contacts']:.0f} against "
            f"{sphere['mean_contacts']:.0f}, pair + wall) x {ratio / more:.2f} the cost of each")


def main(args) -> int:
    threads = [int(t) for t in str(args.threads).split(",") if t]
    if getattr(args, "spray", False):
        return spray_main(args, threads)
    shapes = [s for s in str(getattr(args, "shapes", "sphere,tablet")).split(",") if s]
    unknown = [s for s in shapes if s not in PARTICLES]
    if unknown:
        print(f"pancoat bench: --shapes {','.join(unknown)}: unknown case (the cases are "
              f"{', '.join(PARTICLES)})", file=sys.stderr)
        return EXIT_INPUT
    walls = [w for w in str(getattr(args, "walls", "analytic")).split(",") if w]
    bad = [w for w in walls if w not in WALLS]
    if bad or not walls:
        print(f"pancoat bench: --walls {','.join(bad)}: unknown (the walls are {', '.join(WALLS)})", file=sys.stderr)
        return EXIT_INPUT
    if walls != ["analytic"]:
        return walls_main(args, threads, shapes, walls)
    print(f"pancoat bench: {args.count} particles, 29 cm x 10.5 cm drum, 6 rpm, dt = {DT:g} s, "
          f"{args.steps} timed steps per case; cpus here: {os.cpu_count()}; core built for "
          f"{_engine.INSTRUCTION_SET}{', profile-guided' if _engine.PGO == 'use' else ''}", file=sys.stderr)
    results = {}
    for shape in shapes:
        sim = prepare(shape, args.count, args.settle, args.spin)
        results[shape] = [time_steps(sim, args.steps, t) for t in threads]
    print(f"\n{'case':<8} {'threads':>7} {'wall s':>8} {'particle-steps/s':>17} {f'{CHUNKS} chunks: min - max':>21}"
          f" {'contacts (pp / wall)':>22} {'pairs':>6} {'rebuilds':>8}")
    for shape in shapes:
        for r in results[shape]:
            c = r["contacts"]
            pp = sum(k for k, name in zip(c, r["columns"]) if name.startswith("particle-particle"))
            pw = sum(k for k, name in zip(c, r["columns"]) if name.startswith("particle-wall"))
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
              f"the dissertation's code: ~60)")
    one = {shape: next((r for r in results.get(shape, []) if r["threads"] == 1), None) for shape in ("sphere", "tablet")}
    if one["sphere"] and one["tablet"]:
        print(f"  on one thread: {ratio_line(one['sphere'], one['tablet'])}")
    print("\nto time LIGGGHTS and Yade on the same drum beside pancoat on this machine: "
          "benchmarks/peers of the source repository")
    if getattr(args, "json", None):
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return 0
