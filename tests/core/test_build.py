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
