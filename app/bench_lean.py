"""``pancoat bench --lean``: does a dry scene pay anything for the liquid model?

The engine decides ``liquid_on`` once at construction; a dry engine holds empty liquid
arrays and never calls the liquid code, but the branches that ask are still there, in
the per-pair and per-wall loops, the rebuild's history merge and the step loop.  This
command builds, once, a *liquid-free* copy of core/_engine.pyx with those branches and
the liquid stage deleted (LIQUID_PATCHES; cached under build/liquid-free/ by source
hash) -- the engine as it would be without the liquid model -- and runs the dry sphere
and tablet drum beds with both: CPU time in interleaved rounds (median and quartiles
of the paired ratios, and the ratio of the minima) and instructions inside
Engine._advance under callgrind (load-independent).  The liquid methods themselves are
left in the copy as dead code; only what a dry step executes is removed.

The patches must match the engine text exactly once each, and `hot_liquid_refs`
checks that no liquid reference is left in the functions a step runs: an edit of the
engine that adds a liquid branch to the hot path makes this build fail loudly
(tests/app/test_bench_variants.py checks both against the current engine).
"""
from __future__ import annotations

import re
import sys

import numpy as np

from pancoat import bench_variants

MODULE = "pancoat.core._engine_liquid_free"
WHERE = "app/bench_lean.py LIQUID_PATCHES"

#: (what, text in core/_engine.pyx, replacement): the liquid branches of a step, deleted
LIQUID_PATCHES = (
    ("construction refuses [liquid]",
     '        self.liquid_on = p.get("liquid") is not None\n',
     '        if p.get("liquid") is not None:\n'
     '            raise ValueError("the liquid-free bench engine cannot run a scene with [liquid]")\n'
     '        self.liquid_on = 0\n'),
    ("rebuild: keep bridge state",
     "            if self.liquid_on:\n                for p in range(count):\n"
     "                    self.lo_on[p] = self.l_on[p]\n                    for k in range(3):\n"
     "                        self.lo_hint[p, k] = self.l_hint[p, k]\n",
     ""),
    ("rebuild: restore bridge state",
     "            if self.liquid_on:\n                for p in range(count):\n"
     "                    self.l_on[p] = self.lo_on[p]\n                    for k in range(3):\n"
     "                        self.l_hint[p, k] = self.lo_hint[p, k]\n",
     ""),
    ("rebuild: list cutoff with the rupture gap",
     " + self.skin + self.liquid_reach\n        cs = cut\n",
     " + self.skin\n        cs = cut\n"),
    ("rebuild: merge bridge state of kept pairs",
     "                    if self.liquid_on:\n                        self.l_on[a] = self.lo_on[q]\n"
     "                        for k in range(3):\n"
     "                            self.l_hint[a, k] = self.lo_hint[q, k]\n",
     ""),
    ("rebuild: clear bridge state of new pairs",
     "                    if self.liquid_on:\n                        self.l_on[a] = 0\n"
     "                        for k in range(3):\n                            self.l_hint[a, k] = 0.0\n",
     ""),
    ("the wet contact loops",
     "            elif self.liquid_on:\n"
     "                self._zero_ft()\n"
     '                for kp in prange(self.npairs, num_threads=nth, schedule="static"):\n'
     "                    self._pair_wet(kp, threadid())\n"
     '                for ip in prange(n, num_threads=nth, schedule="static"):\n'
     "                    self._walls_wet(ip, threadid())\n",
     ""),
    ("stage 3b",
     "            if self.liquid_on:\n                self._liquid_dashpots()\n",
     ""),
)

#: the functions a dry step runs (per step, per pair, per particle, per rebuild)
HOT_FUNCTIONS = ("_keep_pairs", "_rebuild", "_accumulate", "_accumulate_at", "_lever", "_velocity_at",
                 "_surface_velocity", "_normal_force",
                 "_apart_by_bounds", "_tablet_pair_contact", "_sphere_pair_contact",
                 "_pair_contact", "_pair_force", "_pair_response", "_pair_sphere", "_pair_apart",
                 "_pair_settle", "_wall_contact",
                 "_wall_force", "_wall_response",
                 "_walls", "_integrate", "_integrate_sphere", "_leapfrog", "_after_move",
                 "_dry_contacts", "_zero_ft", "_advance")
#: step functions that only some versions of the engine have (multi-sphere clumps)
OPTIONAL_HOT_FUNCTIONS = ("_member_pair", "_member_walls")

_DEF = re.compile(r"^    (?:cdef|cpdef|def)\b[^(]*?\b(\w+)\(", re.M)


def hot_liquid_refs(src: str) -> list[tuple[str, str]]:
    """(function, line) of every mention of liquid state in the functions of
    HOT_FUNCTIONS (the Engine's methods; a method runs to the next method)."""
    starts = [(m.start(), m.group(1)) for m in _DEF.finditer(src)]
    missing = set(HOT_FUNCTIONS) - {name for _, name in starts}
    if missing:
        raise bench_variants.PatchError(
            f"core/_engine.pyx has no {', '.join(sorted(missing))} any more: update HOT_FUNCTIONS "
            f"in app/bench_lean.py to the functions a step runs")
    out = []
    for (a, name), nxt in zip(starts, starts[1:] + [(len(src), "")]):
        if name not in HOT_FUNCTIONS and name not in OPTIONAL_HOT_FUNCTIONS:
            continue
        for line in src[a:nxt[0]].splitlines():
            code = line.split("#", 1)[0]
            if re.search(r"liquid|\bl_on\b|\blo_on\b|\bl_hint\b|\blw_|\blq_", code):
                out.append((name, line.strip()))
    return out


def liquid_free_source(src: str | None = None) -> str:
    out = bench_variants.patched_source(LIQUID_PATCHES, src=src, variant="liquid-free", where=WHERE)
    left = hot_liquid_refs(out)
    if left:
        raise bench_variants.PatchError(
            "cannot build the liquid-free engine: core/_engine.pyx has liquid code in the step that "
            f"{WHERE} does not delete: " + "; ".join(f"{f}: {line}" for f, line in left))
    return out


def build_liquid_free(log=sys.stderr) -> str:
    return bench_variants.build_variant(liquid_free_source(), "liquid-free", MODULE, log=log)


def lean_cost(sim, steps: int, rounds: int, liquid_free, normal=None) -> dict:
    """CPU time of ``steps`` steps per round with the normal engine (or ``normal``) and
    the liquid-free one, both fresh twins of ``sim``'s state (so the same trajectory,
    checked at the end), alternating, ``rounds`` rounds; engine.advance only."""
    from pancoat.core.simulation import Engine
    a = bench_variants.twin(sim, normal or Engine)
    b = bench_variants.twin(sim, liquid_free)
    ta, tb = bench_variants.paired_times(lambda: a.engine.advance(steps), lambda: b.engine.advance(steps),
                                         rounds)
    same = all(np.array_equal(a.state[k], b.state[k]) for k in ("position", "velocity", "omega_world"))
    return dict(steps=steps, rounds=rounds, particles=sim.n, normal_seconds=ta, liquid_free_seconds=tb,
                timing=bench_variants.timing_summary(ta, tb), same_trajectory=bool(same))
