"""Does a dry scene pay anything for the liquid model?  On pancoat bench's drum beds.

    .venv/bin/python benchmarks/lean.py [--rounds 31] [--json FILE]

The engine decides ``liquid_on`` once at construction; a dry engine holds empty liquid
arrays and never calls the liquid code, but the branches that ask are still there, in
the per-pair and per-wall loops, the rebuild's history merge and the step loop.  Each
of them is guarded by the compile-time option PANCOAT_LIQUID (core/_engine.pyx), so the
liquid-free build (setup.py's PANCOAT_VARIANT=noliquid; cached under build/variants/) is
the engine as it would be without the liquid model.  This script runs the dry sphere
and tablet beds with both: CPU time in interleaved rounds (median and quartiles of the
paired ratios, and the ratio of the minima) and instructions inside Engine.advance
under callgrind (load-independent).  The liquid methods themselves stay in the
liquid-free build as dead code; only what a dry step executes is compiled out.
"""
from __future__ import annotations

import sys

import numpy as np

import variants


def lean_cost(sim, steps: int, rounds: int, liquid_free, normal=None) -> dict:
    """CPU time of ``steps`` steps per round with the normal engine (or ``normal``) and
    the liquid-free one, both fresh twins of ``sim``'s state (so the same trajectory,
    checked at the end), alternating, ``rounds`` rounds; engine.advance only."""
    from pancoat.core.simulation import Engine
    a = variants.twin(sim, normal or Engine)
    b = variants.twin(sim, liquid_free)
    ta, tb = variants.paired_times(lambda: a.engine.advance(steps), lambda: b.engine.advance(steps), rounds)
    same = all(np.array_equal(a.state[k], b.state[k]) for k in ("position", "velocity", "omega_world"))
    return dict(steps=steps, rounds=rounds, particles=sim.n, normal_seconds=ta, liquid_free_seconds=tb,
                timing=variants.timing_summary(ta, tb), same_trajectory=bool(same))


def main(argv=None) -> int:
    ap = variants.comparison_args(__doc__.split("\n\n")[0])
    args = ap.parse_args(argv)
    shapes = variants.check_args(ap, args)
    (so, module), liquid_free = variants.variant_engine("noliquid")
    base, normal = variants.baseline()
    out = {}
    for shape in shapes:
        sim, state = variants.prepared_bed(shape, args.count, args.settle, args.spin)
        out[shape] = lean_cost(sim, args.steps, args.rounds, liquid_free, normal=normal)
        out[shape]["callgrind"] = variants.callgrind_for({"normal": base, "liquid-free": (so, module)},
                                                         shape, state, args)
    variants.print_comparison("dry scene, engine with the liquid model vs the liquid-free build", "normal",
                              "liquid-free", "liquid cost", out)
    variants.write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
