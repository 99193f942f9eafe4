"""The contact table and the stage list: resolved once from the scene, what the engine
runs, and what --explain prints (core/contact/table.py, core/stages.py)."""
import re

import pytest

from factories import FLOOR, ROOT, TABLET_8MM, scene_toml, sphere

from pancoat.core import _engine, stages
from pancoat.core.contact import table
from pancoat.core.scene import SceneError, load_scene
from pancoat.core.simulation import Simulation

CAPSULE = {"shape": "capsule", "diameter": 0.006, "length": 0.015}
LIQUID = {"viscosity": 0.1, "surface_tension": 0.021, "bridge_volume_ratio": 1.1e-4, "limiting_separation": 1e-3}


def scene(particles, *, liquid=None, drum=True, floor=False, wet_walls=False):
    tables = dict(run={"duration": 1e-3, "dt": 1e-6, "output_interval": 1e-3})
    if drum:
        tables["particles"] = particles | {"count": 12}
        tables["drum"] = {"diameter": 0.12, "width": 0.04, "speed_rpm": 10, "settle_time": 0.0}
    else:
        tables["particles"] = particles
    if floor:
        tables["floor"] = FLOOR
    if liquid is not None:
        tables["liquid"] = liquid | ({"wet_walls": True} if wet_walls else {})
    bodies = () if drum else ({"position": [0, 0, 0.02]},)
    return load_scene(scene_toml(gravity=[0, 0, -9.81], bodies=bodies, **tables))


def explain_stages(text):
    """The stage names of an explain() text, in their order."""
    block = text.split("stages, in step order")[1].split("state arrays")[0]
    return re.findall(r"^\s+\d+ (\w+)", block, flags=re.M)


@pytest.mark.parametrize("particles", [TABLET_8MM, sphere(0.008), CAPSULE])
def test_the_stage_list_is_what_the_engine_runs_and_what_explain_prints(particles):
    dry = Simulation(scene(particles))
    assert dry.engine.stages == tuple(s.name for s in dry.stages)
    assert explain_stages(dry.explain()) == list(dry.engine.stages)
    assert "contacts_dry" in dry.engine.stages and "liquid_dashpots" not in dry.engine.stages
    # the scene changes: the stages change with it
    wet = Simulation(scene(particles, liquid=LIQUID))
    assert explain_stages(wet.explain()) == list(wet.engine.stages)
    assert set(wet.engine.stages) - set(dry.engine.stages) == {"contacts_wet", "liquid_dashpots"}
    assert set(dry.engine.stages) - set(wet.engine.stages) == {"contacts_dry"}
    wet.run(50)
    assert wet.engine.liquid_stage_runs == 50


def test_a_clump_runs_the_member_stages():
    sim = Simulation(scene(TABLET_8MM | {"shape": "multisphere", "spheres": 10}))
    assert sim.engine.stages[:3] == ("place_members", "neighbours", "contacts_members")
    assert sim.engine.kernels == ("sphere_sphere", ("sphere_drum", "sphere_plane", "sphere_plane"))


@pytest.mark.parametrize("particles, kernels", [
    (TABLET_8MM, ("tablet_tablet", ("tablet_plane", "tablet_drum", "tablet_plane", "tablet_plane"))),
    (sphere(0.008), ("sphere_sphere", ("sphere_plane", "sphere_drum", "sphere_plane", "sphere_plane"))),
    (CAPSULE, ("capsule_capsule", ("capsule_plane", "capsule_drum", "capsule_plane", "capsule_plane"))),
])
def test_explain_prints_the_resolved_table_the_engine_holds(particles, kernels):
    sim = Simulation(scene(particles, floor=True))
    assert sim.engine.kernels == kernels
    text = sim.explain()
    rows = text.split("contact table")[1].split("stages, in step order")[0]
    for name in (kernels[0],) + kernels[1]:
        assert name in rows
    # and the kernel files the scene does not use are named as left out
    not_run = text.split("not run:")[1]
    for source, label in table.KERNEL_FILES.items():
        used = source in {sim.contact_table.pair.source} | {k.source for _, k in sim.contact_table.walls}
        assert (label in not_run) != used, (label, not_run)


def test_a_pair_without_a_kernel_is_refused_when_the_scene_loads():
    walls = table.scene_walls(None, None)
    with pytest.raises(table.ContactTableError) as e:
        table.resolve("cube", walls)
    assert e.value.key == "particles.shape" and "cube-cube" in str(e.value)
    # a row whose kernel the engine does not run (a mixed bed) resolves to nothing either
    assert table.PARTICLE_PAIRS[("capsule", "sphere")].name == ""
    # a kernel without the gap cannot carry liquid bridges: refused at load, naming [liquid]
    with pytest.raises(SceneError) as e:
        scene(TABLET_8MM | {"shape": "multisphere", "spheres": 10}, liquid=LIQUID)
    assert e.value.key == "liquid"


def test_every_table_row_the_engine_runs_names_an_engine_kernel():
    rows = (list(table.PARTICLE_PAIRS.values()) + list(table.WALL_PAIRS.values())
            + list(table.MESH_PAIRS.values()))
    named = {k.name for k in rows if k.name}
    assert named == set(_engine.KERNELS)
    for k in rows:
        assert (ROOT / "core" / "contact" / k.source).exists(), k


def test_the_engine_refuses_a_stage_list_that_does_not_fit(monkeypatch):
    good = stages.for_scene
    monkeypatch.setattr(stages, "for_scene", lambda s, t: good(s, t) + (stages.Stage("liquid_dashpots", ""),))
    with pytest.raises(ValueError, match="stage list"):
        Simulation(scene(sphere(0.008)))
    monkeypatch.setattr(stages, "for_scene", lambda s, t: tuple(x for x in good(s, t) if x.name != "integrate"))
    with pytest.raises(ValueError, match="stage list"):
        Simulation(scene(sphere(0.008)))


def test_no_shape_dispatch_in_the_loops_the_simulation_or_the_gui():
    """The step switches on the contact table's kernels only; simulation.py and ui/ ask
    the shape (core/shapes.py), never which shape it is."""
    engine = [ROOT / "core" / "_engine.pyx"] + sorted((ROOT / "core").glob("*.pxi"))
    for path in engine:
        text = path.read_text()
        assert "shape_kind" not in text and "SHAPE_" not in text, path
    for path in [ROOT / "core" / "simulation.py"] + sorted((ROOT / "ui").glob("*.py")):
        text = path.read_text()
        for pattern in (r"\bis_tablet\b", r"\bis_clump\b", r"\bis_sphere\b", r"\bhasattr\(",
                        r"\.shape\s*==", r"tablet_like"):
            assert not re.search(pattern, text), (path, pattern)
