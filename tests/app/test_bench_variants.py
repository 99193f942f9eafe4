"""The engine variants of `pancoat bench --guard` / `--lean` (app/bench_variants.py).

These tests fail when someone edits core/_engine.pyx so that the text patches no longer
apply, or adds liquid code to the step that the liquid-free patches do not delete: the
bench would otherwise measure something else, or not build.  Building a variant takes a
minute and callgrind longer, so neither runs here; the Cython translation of the
patched source (a few seconds) does.
"""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pancoat import bench_guard, bench_lean, bench_variants


def test_guard_patches_apply_once_each_to_the_current_engine():
    src = bench_variants.engine_source()
    for what, old, new in bench_guard.GUARD_PATCHES:
        assert src.count(old) == 1, what
    out = bench_guard._patched_source()
    assert "self.maxdepth_t[tid, 0] = c.depth" not in out
    speed = "if not (v2 <= self.speed_limit2):"
    assert speed not in out
    # a part alone deletes only that part
    one = bench_guard._patched_source(parts=["speed bound"])
    assert speed not in one and "self.maxdepth_t[tid, 0] = c.depth" in one


def test_liquid_patches_apply_and_leave_no_liquid_code_in_the_step():
    src = bench_variants.engine_source()
    before = bench_lean.hot_liquid_refs(src)
    # the check must see the branches the patches delete, or it proves nothing
    assert {f for f, _ in before} == {"_keep_pairs", "_rebuild", "_advance"}, before
    # the dry contact functions call no liquid code at all (the wet copies are separate)
    assert not [r for r in before if r[0] in ("_pair_sphere", "_pair_tablet", "_pair_settle", "_walls",
                                              "_pair_response", "_wall_response")]
    for what, old, new in bench_lean.LIQUID_PATCHES:
        assert src.count(old) == 1, what
    out = bench_lean.liquid_free_source()
    assert bench_lean.hot_liquid_refs(out) == []
    # the liquid model itself is still there (dead code), the dry step only lost its branches
    assert "cdef void _pair_liquid(" in out and "self._pair_wet(" not in out
    assert "self._liquid_dashpots()" not in out
    assert 'raise ValueError("the liquid-free bench engine cannot run a scene with [liquid]")' in out


def test_an_engine_edit_that_moves_a_patched_text_fails_loudly():
    src = bench_variants.engine_source().replace(
        "            elif self.liquid_on:\n",
        "            elif self.liquid_on and n > 0:\n")
    with pytest.raises(bench_variants.PatchError, match="the wet contact loops"):
        bench_lean.liquid_free_source(src)


def test_a_new_liquid_branch_in_the_step_fails_loudly():
    anchor = "            self.step += 1\n"
    src = bench_variants.engine_source()
    assert src.count(anchor) == 1
    src = src.replace(anchor, anchor + "            if self.liquid_walls:\n                self.fail_value = 0.0\n")
    with pytest.raises(bench_variants.PatchError, match=r"_advance: if self\.liquid_walls:"):
        bench_lean.liquid_free_source(src)


def test_a_renamed_step_function_fails_loudly():
    src = bench_variants.engine_source().replace("cdef void _walls(", "cdef void _wall_contacts(")
    with pytest.raises(bench_variants.PatchError, match="_walls"):
        bench_lean.liquid_free_source(src)


@pytest.mark.skipif(shutil.which("cython") is None and not os.path.exists(
    os.path.join(os.path.dirname(sys.executable), "cython")), reason="no cython")
def test_patched_sources_are_valid_cython(tmp_path):
    # both patch sets are disjoint; one translation of the source with both applied
    # catches a patch that leaves broken indentation or a dangling name (a few seconds)
    src = bench_variants.patched_source(bench_guard.GUARD_PATCHES)
    src = bench_lean.liquid_free_source(src)
    pyx = tmp_path / "_engine_variant.pyx"
    pyx.write_text(src)
    cython = shutil.which("cython") or os.path.join(os.path.dirname(sys.executable), "cython")
    inc = os.path.join(bench_variants.ROOT, "build", "cython-include")
    r = subprocess.run([cython, "-3", "-I", inc, str(pyx), "-o", str(tmp_path / "v.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / "v.c").stat().st_size > 100_000


def test_timing_summary():
    t = bench_variants.timing_summary([1.02, 1.10, 1.03], [1.0, 1.0, 1.05])
    assert t["a_min"] == 1.02 and t["b_min"] == 1.0
    assert t["share_of_minima"] == pytest.approx(0.02)
    assert t["share_paired_median"] == pytest.approx(0.02)
    q1, q3 = t["share_paired_quartiles"]
    assert q1 < 0.02 < q3


def test_paired_times_alternate_and_count_every_round():
    calls = []
    ta, tb = bench_variants.paired_times(lambda: calls.append("a"), lambda: calls.append("b"), 4)
    assert len(ta) == len(tb) == 4
    # warm-up a b, then a b / b a / a b / b a
    assert "".join(calls) == "ab" + "ab" + "ba" + "ab" + "ba"


def test_read_callgrind_total(tmp_path):
    p = tmp_path / "cg.out"
    p.write_text("# callgrind format\nversion: 1\nevents: Ir\nfn=(1) f\n3 10\nsummary: 123456\ntotals: 123456\n")
    assert bench_variants.read_callgrind_total(str(p)) == 123456
    p.write_text("events: Ir\n")
    with pytest.raises(RuntimeError):
        bench_variants.read_callgrind_total(str(p))


SCENE = """
[run]
dt = 2e-5
[particles]
shape = "sphere"
diameter = 0.008
count = 30
[drum]
diameter = 0.1
width = 0.03
speed_rpm = 10
settle_time = 0.0
"""


def test_callgrind_child_protocol_and_twin_determinism(tmp_path):
    """What runs inside valgrind, run here without it: the child rebuilds the bed from
    the saved state and reports steps, particle-steps and a checksum that two runs of
    the same engine reproduce (so a differing checksum between variants means a
    different trajectory)."""
    from pancoat.core.scene import load_scene
    from pancoat.core.simulation import Simulation
    sim = Simulation(load_scene(SCENE))
    sim.run(300)
    state = dict({k: np.array(v) for k, v in sim.state.items()}, _omega=sim.engine.omega,
                 _step=sim.engine.step)
    np.savez(tmp_path / "state.npz", **state)
    (tmp_path / "scene.toml").write_text(SCENE)
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(dict(state=str(tmp_path / "state.npz"), scene=str(tmp_path / "scene.toml"),
                                    steps=40, engine=None)))
    outs = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-m", "pancoat.bench_variants", "callgrind-child", str(spec)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        outs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert outs[0] == outs[1]
    assert outs[0]["status"] == 0 and outs[0]["steps"] == 40 and outs[0]["particle_steps"] == 40 * 30
    assert outs[0]["rebuilds"] >= 1        # the twin starts with a fresh neighbour list
    # the twin continues the bed: 40 steps change the state
    a = bench_variants.twin(sim)
    a.engine.advance(40)
    assert not np.array_equal(a.state["position"], sim.state["position"])
