"""What setup.py compiled: the instruction set, and that it changes no result."""
import re
import shutil
import subprocess

import pytest

from pancoat.core import _engine
from pancoat.core.contact import _probe

#: any fused multiply-add or -subtract (FMA3: vfmadd..., vfmsub..., vfnmadd..., vfnmsub...,
#: vfmaddsub..., vfmsubadd...)
FUSED = re.compile(r"\bvfn?m(?:add|sub)\w*")


def test_core_reports_its_instruction_set():
    assert _engine.INSTRUCTION_SET in ("baseline", "x86-64-v3 without FMA (AVX2)", "x86-64-v3 (AVX2, FMA)")
    assert ("-march=x86-64-v3" in _engine.ARCH_FLAGS.split()) == _engine.INSTRUCTION_SET.startswith("x86-64-v3")


def test_core_has_no_fused_multiply_adds():
    """setup.py builds for x86-64-v3 without FMA, so that the results equal the baseline
    build's bit for bit (a fused a*b + c rounds once, and that changed the runs).  GCC's
    vectoriser made a vfmaddsub even under -ffp-contract=off, so the compiled code itself
    is checked, not the flags."""
    objdump = shutil.which("objdump")
    if objdump is None:
        pytest.skip("objdump (binutils) is not installed")
    for mod in (_engine, _probe):
        text = subprocess.run([objdump, "-d", "--no-show-raw-insn", mod.__file__],
                              capture_output=True, text=True, check=True).stdout
        assert len(text) > 100000, mod.__file__
        fused = FUSED.findall(text)
        assert not fused, f"{mod.__file__}: {len(fused)} fused multiply-adds ({sorted(set(fused))[:5]})"


def test_the_installed_engine_leaves_no_compile_time_option_out():
    """The guard and the liquid model are compile-time options (setup.py's
    PANCOAT_VARIANT, for benchmarks only): the engine a user runs has all of them."""
    assert _engine.VARIANT == ""
    assert (_engine.STATUS_OK, _engine.STATUS_NONFINITE, _engine.STATUS_OVERLAP, _engine.STATUS_SPEED) == (0, 1, 2, 3)


def test_core_reports_how_it_was_laid_out():
    assert _engine.PGO in ("", "generate", "use")
    # a counting build is only ever the training's, never what make leaves installed
    assert _engine.PGO != "generate"


DRUMS = {
    "tablet": """
[run]
duration = 1.0
dt = 1.5e-5
[material]
friction = 0.4
wall_friction = 0.4
[particles]
shape = "tablet"
diameter = 0.008
center_thickness = 0.0051
edge_thickness = 0.0032
count = 120
[drum]
diameter = 0.1
width = 0.03
speed_rpm = 30.0
settle_time = 0.0
""",
}
DRUMS["sphere"] = DRUMS["tablet"].replace(
    'shape = "tablet"\ndiameter = 0.008\ncenter_thickness = 0.0051\nedge_thickness = 0.0032',
    'shape = "sphere"\ndiameter = 0.00756')


@pytest.mark.parametrize("shape", sorted(DRUMS))
def test_profile_guided_engine_gives_the_plain_builds_results_bit_for_bit(shape):
    """make builds the engine profile-guided (packaging/build_core.py): GCC lays the code
    out by the training's branch counts but may not change the arithmetic.  The plain
    build of the same source (PANCOAT_VARIANT=plain, the way pip builds it) must give
    the same trajectory to the last bit: 120 bodies falling into a turning drum and
    piling up, 0.18 s (contacts, history, certificates, walls)."""
    if _engine.PGO != "use":
        pytest.skip("the installed engine is a plain build (not make's profile-guided one)")
    import numpy as np
    from pancoat.core import simulation
    from pancoat.core.scene import load_scene
    bc = _build_core_module()
    plain = bc.load_engine_class(*bc.build_variant("plain"))
    scene = load_scene(DRUMS[shape])
    a = simulation.Simulation(scene)
    orig = simulation.Engine
    simulation.Engine = plain
    try:
        b = simulation.Simulation(scene)
    finally:
        simulation.Engine = orig
    assert type(b.engine) is plain and type(a.engine) is not plain
    for k, v in a.state.items():
        assert np.array_equal(v, b.state[k]), k           # the same start
    a.engine.set_threads(1)
    b.engine.set_threads(1)
    for _ in range(4):
        assert a.engine.advance(3000) == (0, 3000) and b.engine.advance(3000) == (0, 3000)
    assert sum(a.counts()) > 120, a.counts()          # a heap by now
    for k in ("position", "velocity", "orientation", "omega_world"):
        assert np.array_equal(a.state[k], b.state[k]), k


def _build_core_module():
    import importlib.util
    import pathlib
    path = pathlib.Path(__file__).resolve().parents[2] / "packaging" / "build_core.py"
    spec = importlib.util.spec_from_file_location("pancoat_build_core", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_build_core_rebuilds_unless_this_engine_file_was_built_from_these_sources(tmp_path, monkeypatch):
    """make's build step is skipped only when the key (sources, flags, compiler) and the
    engine file itself match what the profile-guided build left; a missing engine, a
    missing key, a plain rebuild in place, or a changed source asks for the build again."""
    bc = _build_core_module()
    monkeypatch.setattr(bc, "ROOT", str(tmp_path))
    monkeypatch.setattr(bc, "KEY_FILE", str(tmp_path / "build" / "pgo" / "key"))
    (tmp_path / "core" / "contact").mkdir(parents=True)
    (tmp_path / "build" / "pgo").mkdir(parents=True)
    engine = tmp_path / "core" / "_engine.cpython-311-x86_64-linux-gnu.so"
    probe = tmp_path / "core" / "contact" / "_probe.cpython-311-x86_64-linux-gnu.so"
    spray = tmp_path / "core" / "_spray.cpython-311-x86_64-linux-gnu.so"
    assert not bc._up_to_date("k1")                     # nothing built, no key
    engine.write_bytes(b"profile-guided")
    probe.write_bytes(b"probe")
    spray.write_bytes(b"spray")
    assert not bc._up_to_date("k1")                     # built, but no key
    (tmp_path / "build" / "pgo" / "key").write_text(bc._stamp("k1"))
    assert bc._up_to_date("k1")
    spray.unlink()                                      # an extension is missing
    assert not bc._up_to_date("k1")
    spray.write_bytes(b"spray")
    assert not bc._up_to_date("k2")                     # sources or flags changed
    engine.write_bytes(b"a plain build, by hand")       # same sources, another file
    assert not bc._up_to_date("k1")
    (tmp_path / "build" / "pgo" / "key").write_text(bc._stamp("k1"))
    engine.unlink()                                     # e.g. after an interrupted build
    assert not bc._up_to_date("k1")
