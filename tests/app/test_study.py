"""The thesis-drum study's plan: every bundled scene loads, and --quick is the documented
reduction (a third of the width and particles, 3 s of rotation, softer polystyrene)."""
import pytest

from pancoat import study
from pancoat.core.scene import load_scene


def test_full_plan_loads_every_case_as_written():
    full = study.plan(quick=False)
    assert len(full) == len(study.CASES)
    for case, scene, overrides, cost in full:
        assert overrides == ["run.threads=1"] and cost > 0
        assert scene.run.duration == 8.0 or case.name.endswith("_1500")


def test_quick_plan_is_the_documented_reduction():
    full = {c.name: s for c, s, _, _ in study.plan(quick=False)}
    quick = study.plan(quick=True)
    assert 0 < len(quick) < len(full)
    for case, scene, _, _ in quick:
        base = full[case.name]
        assert scene.run.duration == study.QUICK_ROTATION
        assert scene.drum.width == pytest.approx(base.drum.width / 3)
        if base.particles.count is not None:
            assert scene.particles.count == round(base.particles.count / 3)
        if base.material.normal_model == "hertz":
            assert scene.material.youngs_modulus == pytest.approx(base.material.youngs_modulus * 1e-3)
        else:
            assert scene.material == base.material
