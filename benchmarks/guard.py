"""What the run-time guard costs, on pancoat bench's drum beds.

    .venv/bin/python benchmarks/guard.py [--parts overlap,speed] [--rounds 31] [--json FILE]

The guard has two parts:

- in the engine (nogil): the deepest overlap of each step (one compare per contact) and
  its check against 10 % of the size; a speed bound per particle (a few multiplies and
  one compare, folded into the integration loop; NaN fails it too);
- in Python, after each chunk of steps: the energy-growth check (one O(N) pass).

The engine has no run-time switch for its part (a branch would cost about as much as
the compare); it has compile-time ones (core/_engine.pyx: PANCOAT_GUARD_OVERLAP,
PANCOAT_GUARD_SPEED).  This script builds, once, the engine with them off (setup.py's
PANCOAT_VARIANT=noguard, or nooverlapguard / nospeedguard for one part; cached under
build/variants/) and times the same prepared bed with both engines, alternating,
several rounds; the Python part is timed directly.  It needs Cython and a C compiler,
as ``make build`` does, and valgrind for the instruction counts.
"""
from __future__ import annotations

import sys
import time

import numpy as np

import variants

#: --parts -> PANCOAT_VARIANT
PARTS = {"overlap": "nooverlapguard", "speed": "nospeedguard"}


def guard_variant(parts: list[str] | None) -> str:
    """PANCOAT_VARIANT that compiles out the guard ``parts`` (all when None)."""
    if not parts or set(parts) == set(PARTS):
        return "noguard"
    return ",".join(PARTS[p] for p in sorted(set(parts)))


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

    a = variants.twin(sim, normal or Engine)
    b = variants.twin(sim, guard_free) if guard_free is not None else None
    if b is not None:
        with_guard, without = variants.paired_times(runner(a, True), runner(b, False), rounds)
    else:
        with_guard, _ = variants.paired_times(runner(a, True), lambda: None, rounds)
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
        t = variants.timing_summary(with_guard, without)
        out.update(without_guard_seconds=without, guard_share=t["share_paired_median"],
                   guard_share_quartiles=t["share_paired_quartiles"],
                   guard_share_of_minima=t["share_of_minima"], timing=t, same_trajectory=bool(same))
    return out


def main(argv=None) -> int:
    ap = variants.comparison_args(__doc__.split("\n\n")[0])
    ap.add_argument("--parts", metavar="PART,...",
                    help=f"compile out only these guard parts ({', '.join(PARTS)}; default both)")
    args = ap.parse_args(argv)
    shapes = variants.check_args(ap, args)
    parts = [p.strip() for p in args.parts.split(",") if p.strip()] if args.parts else None
    bad = [p for p in parts or () if p not in PARTS]
    if bad:
        ap.error(f"--parts {','.join(bad)}: not a guard part (allowed: {', '.join(PARTS)})")
    (so, module), guard_free = variants.variant_engine(guard_variant(parts))
    base, normal = variants.baseline()
    out = {}
    for shape in shapes:
        sim, state = variants.prepared_bed(shape, args.count, args.settle, args.spin)
        out[shape] = guard_cost(sim, args.steps, rounds=args.rounds, guard_free=guard_free, normal=normal)
        out[shape]["timing"]["rounds"] = args.rounds
        out[shape]["callgrind"] = variants.callgrind_for({"with guard": base, "guard-free": (so, module)},
                                                         shape, state, args)
    worst_ir = variants.print_comparison("run-time guard cost", "with guard", "guard-free", "guard cost", out)
    print("\nthe Python energy check after each chunk (run() calls it; timed alone): "
          + ", ".join(f"{s} {100 * r['python_share']:.3f}%" for s, r in out.items()))
    wall = max(r["guard_share"] for r in out.values())
    py = max(r["python_share"] for r in out.values())
    if worst_ir is not None:
        print(f"guard cost: largest {100 * worst_ir:.2f} % by instruction count + {100 * py:.3f} % Python; "
              f"CPU time paired median largest {100 * wall:.2f} %")
    else:
        print(f"guard cost: CPU time paired median largest {100 * wall:.2f} % + {100 * py:.3f} % Python "
              f"(valgrind gives the load-independent count)")
    variants.write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
