"""Mesh walls in the engine: a floor of many triangles against the analytic [floor], a
fold crossed without energy gain or a force jump, the feature rule, and a restart."""
import math

import numpy as np
import pytest

from pancoat.core import mesh
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation

TABLET = ('[particles]\nshape = "tablet"\ndiameter = 0.008\ncenter_thickness = 0.0051\n'
          'edge_thickness = 0.0032\n')
SPHERE = '[particles]\nshape = "sphere"\ndiameter = 0.006\n'


def grid(size, n, rotation=None):
    """An n x n grid of squares split into 2 n^2 coplanar triangles in the plane z = 0."""
    xs = np.linspace(-size / 2, size / 2, n + 1)
    v = np.array([(x, y, 0.0) for y in xs for x in xs])
    f = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            f += [(a, a + 1, a + n + 2), (a, a + n + 2, a + n + 1)]
    t = mesh.Triangles(v, np.array(f))
    return t if rotation is None else t.transformed(1.0, rotation)


def fold(angle_deg, length=0.04, width=0.02, n=8):
    """Two strips of triangles meeting at x = 0: z = 0 for x < 0, and rising (angle > 0,
    a valley) or falling (angle < 0, a ridge) at |angle| for x > 0."""
    t = math.radians(angle_deg)
    xs = np.linspace(-length / 2, 0.0, n + 1)
    us = np.linspace(0.0, length / 2, n + 1)[1:]
    ys = np.linspace(-width / 2, width / 2, 5)
    line = [(x, 0.0) for x in xs] + [(u * math.cos(t), u * math.sin(t)) for u in us]
    v = np.array([(x, y, z) for y in ys for x, z in line])
    m = len(line)
    f = []
    for j in range(len(ys) - 1):
        for i in range(m - 1):
            a = j * m + i
            f += [(a, a + 1, a + m + 1), (a, a + m + 1, a + m)]
    return mesh.Triangles(v, np.array(f))


def run_positions(text, steps, chunk):
    sim = Simulation(load_scene(text))
    out = []
    for _ in range(steps // chunk):
        sim.run(chunk)
        out.append(sim.state["position"][0].copy())
    return sim, np.array(out)


def test_tablet_sliding_across_many_triangles_follows_the_analytic_floor(tmp_path):
    # a floor tilted by 7 deg about an oblique axis, cut into 2 mm squares (the tablet
    # is 8 mm across: it crosses dozens of shared edges, and touches several triangles)
    rot = mesh.rotation_matrix((0.3, 1.0, 0.0), 7.0)
    normal = rot @ np.array([0.0, 0.0, 1.0])
    mesh.write_stl(str(tmp_path / "floor.stl"), grid(0.12, 60, rot))
    floor_stl = mesh.read_stl(str(tmp_path / "floor.stl"))
    # the file stores float32: take the analytic plane through the stored triangles
    c = floor_stl.corners[0]
    n = np.cross(c[1] - c[0], c[2] - c[0]); n /= np.linalg.norm(n)
    assert n @ normal > 0.99999
    p = np.array([-0.02, 0.004, 0.0])
    x0 = p - ((p - c[0]) @ n) * n + n * (0.00255 - 2e-6)      # on the plane, inside the mesh
    # the tablet lies flat on the plane: its orientation turns body z onto n
    axis = np.cross([0, 0, 1.0], n); angle = math.degrees(math.asin(np.linalg.norm(axis)))
    vel = np.array([0.3, 0.05, 0.0]); vel -= (vel @ n) * n
    body = (f"[[body]]\nposition = [{float(x0[0])!r}, {float(x0[1])!r}, {float(x0[2])!r}]\n"
            f"velocity = [{float(vel[0])!r}, {float(vel[1])!r}, {float(vel[2])!r}]\n"
            f"angular_velocity = [0.0, 0.0, 20.0]\n"
            f"orientation = {{axis = [{float(axis[0])!r}, {float(axis[1])!r}, {float(axis[2])!r}], angle_deg = {float(angle)!r}}}\n")
    head = "[run]\nduration = 0.2\ndt = 2e-6\n[material]\nfriction = 0.3\nwall_friction = 0.3\n" + TABLET
    plane = f"[floor]\npoint = [{float(c[0][0])!r}, {float(c[0][1])!r}, {float(c[0][2])!r}]\nnormal = [{float(n[0])!r}, {float(n[1])!r}, {float(n[2])!r}]\n"
    mfile = (tmp_path / "floor.stl").as_posix()
    _, a = run_positions(head + plane + body, 100_000, 5_000)
    sim, b = run_positions(head + body + f'[[mesh]]\nfile = "{mfile}"\nmoves_with = "lab"\n', 100_000, 5_000)
    travel = np.linalg.norm(a[-1] - a[0])
    assert travel > 0.02                      # it slid across ~10 triangles' widths
    assert np.max(np.linalg.norm(a - b, axis=1)) < 1e-6
    assert sim.engine.counts()[3] + sim.engine.counts()[4] == 1   # one contact, not one per triangle


@pytest.mark.parametrize("angle", [10.0, -10.0])
def test_sphere_rolling_across_a_fold_gains_no_energy_and_its_force_is_continuous(tmp_path, angle):
    """A 10 deg valley (angle > 0) and ridge (< 0): the sphere rolls from one strip of
    triangles onto the other, through the fold's edge contact on the ridge."""
    mesh.write_stl(str(tmp_path / "fold.stl"), fold(angle))
    r, v = 0.003, (0.06 if angle > 0 else 0.1)
    head = "[run]\nduration = 0.25\ndt = 1e-6\n[material]\nfriction = 0.5\nwall_friction = 0.5\n" + SPHERE
    walls = f'[[mesh]]\nfile = "{(tmp_path / "fold.stl").as_posix()}"\nmoves_with = "lab"\n'
    probe = load_scene(head + "[[body]]\nposition = [0, 0, 0.01]\n" + walls)
    m = Simulation(probe).state["mass"][0]
    rest = m * 9.81 / probe.material.loading_stiffness      # on the loading line: at rest
    body = (f"[[body]]\nposition = [-0.004, 0.0, {float(r - rest)!r}]\nvelocity = [{v!r}, 0.0, 0.0]\n"
            f"angular_velocity = [0.0, {v / r!r}, 0.0]\n")
    sim = Simulation(load_scene(head + body + walls))
    e0 = sum(sim.energy())
    forces, energies = [], []
    while sim.state["position"][0, 0] < -0.001:
        sim.run(100)
        energies.append(sum(sim.energy()))
    for _ in range(80_000):                # one step at a time across the fold
        sim.run(1)
        forces.append(np.linalg.norm(sim.state["force_torque"][0, :3]))
        energies.append(sum(sim.energy()))
        if sim.state["position"][0, 0] > 0.001:
            break
    forces, energies = np.array(forces), np.array(energies)
    assert sim.state["position"][0, 0] > 0.001            # it crossed the fold
    if angle < 0:
        assert forces.min() > 0.1 * m * 9.81                 # over the ridge it stays on
    # continuous: in a step the force changes by at most what the stiffest line of the
    # law gives over the step's approach (k2 v dt: the valley's face is struck at
    # v sin 10 deg), never by a contact appearing, vanishing or doubling at once (~ m g)
    k2 = probe.material.unloading_stiffness
    jump = np.max(np.abs(np.diff(forces)))
    assert jump < k2 * v * 1e-6, (jump / (m * 9.81), k2 * v * 1e-6 / (m * 9.81))
    # kinetic + potential never exceeds the start's by more than the elastic energy the
    # contact held at rest (which it gives back where the ridge unloads it)
    assert np.max(energies) <= e0 + 0.5 * m * 9.81 * rest


WET = ("[liquid]\nviscosity = 0.1\nsurface_tension = 0.02\nbridge_volume_ratio = 1e-3\n"
       "wet_walls = true\n")


def test_a_wet_tablet_on_many_triangles_follows_the_wet_analytic_floor(tmp_path):
    """liquid.wet_walls on a mesh: a tablet dropped at a slant onto a tilted floor of
    2 mm triangles, bouncing and sliding across shared edges with its bridge (formed on
    touch, alive apart, its gap from the triangles' exact kernels), follows the same
    tablet on the analytic [floor] with the same bridge."""
    rot = mesh.rotation_matrix((0.3, 1.0, 0.0), 7.0)
    mesh.write_stl(str(tmp_path / "floor.stl"), grid(0.12, 60, rot))
    c = mesh.read_stl(str(tmp_path / "floor.stl")).corners[0]
    n = np.cross(c[1] - c[0], c[2] - c[0]); n /= np.linalg.norm(n)
    p = np.array([-0.02, 0.004, 0.0])
    x0 = p - ((p - c[0]) @ n) * n + n * 0.0028               # 0.25 mm above the plane
    vel = np.array([0.25, 0.05, 0.0]); vel -= (vel @ n) * n; vel -= 0.15 * n
    axis = np.cross([0, 0, 1.0], n); angle = math.degrees(math.asin(np.linalg.norm(axis))) + 3.0
    body = (f"[[body]]\nposition = [{float(x0[0])!r}, {float(x0[1])!r}, {float(x0[2])!r}]\n"
            f"velocity = [{float(vel[0])!r}, {float(vel[1])!r}, {float(vel[2])!r}]\n"
            f"angular_velocity = [0.0, 0.0, 20.0]\n"
            f"orientation = {{axis = [{float(axis[0])!r}, {float(axis[1])!r}, {float(axis[2])!r}], angle_deg = {float(angle)!r}}}\n")
    head = ("[run]\nduration = 0.08\ndt = 2e-6\n[material]\nfriction = 0.3\nwall_friction = 0.3\n"
            + TABLET + WET)
    plane = (f"[floor]\npoint = [{float(c[0][0])!r}, {float(c[0][1])!r}, {float(c[0][2])!r}]\n"
             f"normal = [{float(n[0])!r}, {float(n[1])!r}, {float(n[2])!r}]\n")
    mfile = (tmp_path / "floor.stl").as_posix()
    a_sim, a = run_positions(head + plane + body, 40_000, 1_000)
    b_sim, b = run_positions(head + body + f'[[mesh]]\nfile = "{mfile}"\nmoves_with = "lab"\n', 40_000, 1_000)
    height = (a - c[0]) @ n
    assert height.max() - height.min() > 1e-3                     # it bounced, its bridge apart
    assert np.linalg.norm(a[-1] - a[0]) > 0.005                  # across triangles of 2 mm
    assert a_sim.engine.bridge_dissipation > 0.0
    # (the file's float32 corners tilt each triangle's normal from n in the last bits)
    assert b_sim.engine.bridge_dissipation == pytest.approx(a_sim.engine.bridge_dissipation, rel=1e-3)
    assert b_sim.engine.bridge_count() == a_sim.engine.bridge_count() == (0, 1)
    assert np.max(np.linalg.norm(a - b, axis=1)) < 1e-6


def test_a_wet_mesh_bridge_lives_apart_and_breaks_at_the_rupture_gap(tmp_path):
    """A sphere pulled off a wetted mesh floor: the bridge outlives the touch, and
    breaks when the gap passes the rupture distance, as on the analytic floor."""
    def run(walls):
        text = ("gravity = [0.0, 0.0, 0.0]\n[run]\nduration = 0.05\ndt = 1e-6\n" + SPHERE + WET
                + "[[body]]\nposition = [0.0011, 0.0007, 0.002999]\nvelocity = [0.01, 0.0, 0.1]\n" + walls)
        sim = Simulation(load_scene(text))
        seen = []
        for _ in range(100):
            sim.run(200)
            seen.append((sim.state["position"][0, 2] - 0.003, sim.engine.bridge_count()[1]))
        return np.array(seen)
    tri = mesh.Triangles(np.array([[-0.01, -0.01, 0.0], [0.01, -0.01, 0.0], [0.01, 0.01, 0.0],
                                   [-0.01, 0.01, 0.0]]), np.array([[0, 1, 2], [0, 2, 3]]))
    mesh.write_stl(str(tmp_path / "sq.stl"), tri)
    m = run(f'[[mesh]]\nfile = "{(tmp_path / "sq.stl").as_posix()}"\nmoves_with = "lab"\n')
    a = run("[floor]\npoint = [0, 0, 0]\nnormal = [0, 0, 1]\n")
    assert np.array_equal(a[:, 1], m[:, 1])
    assert np.max(np.abs(a[:, 0] - m[:, 0])) < 1e-9
    alive_apart = (m[:, 1] == 1) & (m[:, 0] > 1e-5)
    assert alive_apart.any()


@pytest.mark.parametrize("wet", [False, True])
def test_a_restart_from_a_checkpoint_state_is_bit_identical_with_meshes(wet):
    text = ("[run]\nduration = 0.3\n[drum]\ndiameter = 0.08\nwidth = 0.03\nspeed_rpm = 30\n"
            "fill_fraction = 0.25\n[drum.baffles]\ncount = 3\nheight = 0.01\n" + SPHERE + (WET if wet else ""))
    a = Simulation(load_scene(text))
    a.run(a.settle_steps + 4000)
    st, sim_state = a.engine.get_state(), {k: v.copy() for k, v in a.state.items()}
    assert a.engine.ntri == 36 and np.count_nonzero(st["ms_tri"] >= 0) > 0
    assert not wet or np.count_nonzero(st["lm_on"]) > 0
    a.run(2000)
    b = Simulation(load_scene(text))
    for k, v in sim_state.items():
        b.state[k][...] = v
    b.engine.set_state(st)
    b.run(2000)
    assert np.array_equal(a.state["position"], b.state["position"])
    assert np.array_equal(a.state["velocity"], b.state["velocity"])


def test_explain_shows_the_mesh_walls_only_when_the_scene_has_them():
    base = ("[run]\nduration = 0.1\n[drum]\ndiameter = 0.08\nwidth = 0.03\nspeed_rpm = 30\n"
            "fill_fraction = 0.2\n" + SPHERE)
    plain = Simulation(load_scene(base))
    baffled = Simulation(load_scene(base + "[drum.baffles]\ncount = 3\nheight = 0.01\n"))
    assert plain.engine.ntri == 0 and plain.engine.mesh_kernels is None
    text = plain.explain()
    assert "sphere_triangle" not in text and "mesh walls (no [[mesh]], no drum.baffles)" in text
    text = baffled.explain()
    assert "sphere-mesh" in text and "3 baffles: 36 triangles, turning with the drum" in text
    assert "_triangle.pxd" not in text.split("not run:")[1]
