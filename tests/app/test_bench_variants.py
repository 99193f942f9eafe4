"""The engine variants of benchmarks/guard.py and benchmarks/lean.py (benchmarks/variants.py).

The variants are compile-time options of core/_engine.pyx (setup.py's PANCOAT_VARIANT);
the tests check that the options do what they say (a build with the guard and the
liquid branches compiled out lets a runaway overlap through and refuses a wet scene)
and the drivers' own logic, offline: the timing, the callgrind protocol without
valgrind.  The variant build takes about a minute once, then comes from build/variants/.
"""
import importlib.util
import json
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
spec = importlib.util.spec_from_file_location("variants", ROOT / "benchmarks" / "variants.py")
variants = importlib.util.module_from_spec(spec)
spec.loader.exec_module(variants)


def test_variant_names_become_macros_and_arch_flags_round_trip():
    bc = variants.build_core()
    assert bc.variant_arch("-march=x86-64-v3 -mno-fma -mprefer-vector-width=128") == "x86-64-v3"
    assert bc.variant_arch("") == "portable"
    with pytest.raises(ValueError):
        bc.build_variant(" , ")


def test_guard_parts_pick_the_variant():
    import guard
    assert guard.guard_variant(None) == "noguard"
    assert guard.guard_variant(["speed", "overlap"]) == "noguard"
    assert guard.guard_variant(["speed"]) == "nospeedguard"
    assert guard.guard_variant(["overlap"]) == "nooverlapguard"


OVERLAPPING = """
[run]
dt = 2e-5
[particles]
shape = "sphere"
diameter = 0.008
count = 2
[drum]
diameter = 0.1
width = 0.03
speed_rpm = 0
settle_time = 0.0
"""


@pytest.mark.slow      # the variant's first build (-O1: about 20 s); then from build/variants/
@pytest.mark.skipif(shutil.which(os.environ.get("CC", "cc")) is None, reason="no C compiler")
def test_a_build_without_guard_and_liquid_lets_an_overlap_through_and_refuses_liquid():
    from pancoat.core import _engine
    from pancoat.core.scene import load_scene
    from pancoat.core.simulation import Simulation
    # (what the options leave out does not depend on the optimisation: -O1 builds faster)
    (path, module), cls = variants.variant_engine("noguard,noliquid", opt="-O1")
    assert module == "pancoat.core._engine_noguard_noliquid"
    product = Simulation(load_scene(OVERLAPPING))
    lean = variants.twin(product, cls)
    assert type(lean.engine) is cls and _engine.VARIANT == ""
    for s in (product, lean):
        # two bodies placed half a diameter into each other: a runaway overlap
        s.state["position"][1] = s.state["position"][0] + [0.004, 0.0, 0.0]
        s.state["velocity"][...] = 0.0
    product.engine.set_threads(1)
    status, done = product.engine.advance(5)
    assert (status, done) == (_engine.STATUS_OVERLAP, 0)
    assert lean.engine.advance(5) == (_engine.STATUS_OK, 5)     # nothing checked the overlap
    with pytest.raises(ValueError, match="without the liquid model"):
        variants.twin(load_scene(OVERLAPPING + "[liquid]\nviscosity = 0.1\nsurface_tension = 0.021\n"
                                 "bridge_volume_ratio = 1.1e-4\n"), cls, _state(product))


def _state(sim):
    return dict({k: np.array(v, copy=True) for k, v in sim.state.items()},
                _omega=sim.engine.omega, _step=sim.engine.step)


def test_timing_summary():
    t = variants.timing_summary([1.02, 1.10, 1.03], [1.0, 1.0, 1.05])
    assert t["a_min"] == 1.02 and t["b_min"] == 1.0
    assert t["share_of_minima"] == pytest.approx(0.02)
    assert t["share_paired_median"] == pytest.approx(0.02)
    q1, q3 = t["share_paired_quartiles"]
    assert q1 < 0.02 < q3


def test_paired_times_alternate_and_count_every_round():
    calls = []
    ta, tb = variants.paired_times(lambda: calls.append("a"), lambda: calls.append("b"), 4)
    assert len(ta) == len(tb) == 4
    # warm-up a b, then a b / b a / a b / b a
    assert "".join(calls) == "ab" + "ab" + "ba" + "ab" + "ba"


def test_read_callgrind_total(tmp_path):
    p = tmp_path / "cg.out"
    p.write_text("# callgrind format\nversion: 1\nevents: Ir\nfn=(1) f\n3 10\nsummary: 123456\ntotals: 123456\n")
    assert variants.read_callgrind_total(str(p)) == 123456
    p.write_text("events: Ir\n")
    with pytest.raises(RuntimeError):
        variants.read_callgrind_total(str(p))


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
        r = subprocess.run([sys.executable, variants.__file__, "callgrind-child", str(spec)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        outs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert outs[0] == outs[1]
    assert outs[0]["status"] == 0 and outs[0]["steps"] == 40 and outs[0]["particle_steps"] == 40 * 30
    assert outs[0]["rebuilds"] >= 1        # the twin starts with a fresh neighbour list
    # the twin continues the bed: 40 steps change the state
    a = variants.twin(sim)
    a.engine.advance(40)
    assert not np.array_equal(a.state["position"], sim.state["position"])
