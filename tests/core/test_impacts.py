"""The impact-energy spectrum: the engine's counts by kind and energy, the file's
cumulative counts and their analysis."""
import math

import numpy as np
import pytest

from pancoat.core import _engine, mesh
from pancoat.core.impacts import analyze_impacts
from pancoat.core.runner import run_to_file
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation

SPHERE = '[particles]\nshape = "sphere"\ndiameter = 0.006\n'
EDGES = np.asarray(_engine.IMPACT_EDGES)


def bin_of(e):
    return int(np.searchsorted(EDGES, e, side="right")) - 1


@pytest.mark.parametrize("model", ["walton-braun", "hertz"])
def test_a_drop_counts_its_first_impact_at_m_g_h(tmp_path, model):
    h = 0.02
    r = 0.003
    mat = f'[material]\nnormal_model = "{model}"\nfriction = 0.3\n' + (
        "youngs_modulus = 1e8\n" if model == "hertz" else "")
    text = (f"[run]\nduration = 0.2\n{mat}" + SPHERE + f"[[body]]\nposition = [0, 0, {r + h!r}]\n"
            "[floor]\npoint = [0, 0, 0]\nnormal = [0, 0, 1]\n")
    sim = Simulation(load_scene(text))
    m = sim.state["mass"][0]
    steps = int(math.sqrt(2 * h / 9.81) / sim.dt) + int(2e-3 / sim.dt)   # the fall and the first contact
    sim.run(steps)
    imp = sim.engine.impacts()
    assert imp.shape == (2, 48)
    assert imp[0].sum() == 0 and imp[1].sum() == 1
    assert int(np.argmax(imp[1])) == bin_of(m * 9.81 * h)
    sim.run(int(0.15 / sim.dt))          # it bounces on: one count per bounce, each lower
    assert imp[1].sum() < sim.engine.impacts()[1].sum()
    # the wall history of a contact that has parted is cleared (Hertz too)
    st = sim.engine.get_state()
    if sim.state["position"][0, 2] > r * 1.01:
        assert np.all(st["w_T"] == 0) and np.all(st["w_dmax"] == 0)


def test_a_head_on_pair_counts_the_reduced_mass_and_a_mesh_its_own_row(tmp_path):
    u = 0.2
    text = ("[run]\nduration = 0.01\n[material]\nfriction = 0.0\n" + SPHERE + "gravity = [0, 0, 0]\n")
    text = "gravity = [0.0, 0.0, 0.0]\n" + text.replace("gravity = [0, 0, 0]\n", "")
    text += (f"[[body]]\nposition = [-0.0032, 0, 0]\nvelocity = [{u / 2!r}, 0, 0]\n"
             f"[[body]]\nposition = [0.0032, 0, 0]\nvelocity = [{-u / 2!r}, 0, 0]\n")
    sim = Simulation(load_scene(text))
    sim.run(int(3e-3 / sim.dt))
    m = sim.state["mass"][0]
    imp = sim.engine.impacts()
    assert imp[0].sum() == 1 and int(np.argmax(imp[0])) == bin_of(0.25 * m * u * u)
    # a floor of triangles: the mesh's row, at m g h again
    tri = mesh.Triangles(np.array([[-0.05, -0.05, 0], [0.05, -0.05, 0], [0.05, 0.05, 0], [-0.05, 0.05, 0.0]]),
                         np.array([[0, 1, 2], [0, 2, 3]]))
    mesh.write_stl(str(tmp_path / "floor.stl"), tri)
    h = 0.01
    text = ("[run]\nduration = 0.2\n" + SPHERE + f"[[body]]\nposition = [0.001, 0.002, {0.003 + h!r}]\n"
            f'[[mesh]]\nfile = "{(tmp_path / "floor.stl").as_posix()}"\nmoves_with = "lab"\n')
    sim = Simulation(load_scene(text))
    assert sim.impact_kinds == ("particle-particle", "walls", "mesh: floor.stl")
    sim.run(int(math.sqrt(2 * h / 9.81) / sim.dt) + int(2e-3 / sim.dt))
    imp = sim.engine.impacts()
    assert imp.shape == (3, 48) and imp[:2].sum() == 0 and imp[2].sum() == 1
    assert int(np.argmax(imp[2])) == bin_of(sim.state["mass"][0] * 9.81 * h)


def test_the_file_keeps_cumulative_counts_and_the_analysis_reads_a_window(tmp_path):
    text = ("[run]\nduration = 0.4\noutput_interval = 0.02\n[drum]\ndiameter = 0.06\nwidth = 0.02\n"
            "speed_rpm = 40\nfill_fraction = 0.3\n[drum.baffles]\ncount = 3\nheight = 0.006\n" + SPHERE)
    out = tmp_path / "run.h5"
    r = run_to_file(Simulation(load_scene(text)), out, "test", checkpoint=False)
    assert r.status == "done"
    import h5py
    with h5py.File(out) as f:
        c = f["contacts/impacts"][:]
        kinds = [k.decode() if isinstance(k, bytes) else k for k in f["contacts/impacts"].attrs["kinds"]]
    assert kinds == ["particle-particle", "walls", "mesh: 3 baffles"]
    assert np.all(np.diff(c.sum(axis=2), axis=0) >= 0)          # cumulative
    a = analyze_impacts(out)
    total = c[-1] - c[np.searchsorted(np.asarray(h5py.File(out)["frames/time"]), a.window[0] - 1e-12)]
    assert [k.impacts for k in a.kinds] == [int(x) for x in total.sum(axis=1)]
    pp = a.kinds[0]
    assert pp.impacts > 100 and 0 < pp.median_energy < pp.p90_energy
    assert a.kinds[2].impacts > 0                                # the baffles are struck
    d = a.to_dict()
    assert set(d["kinds"]) == set(kinds) and len(d["edges"]) == 49
