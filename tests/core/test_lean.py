"""A scene runs only what it needs: a dry sphere drum touches no liquid or tablet code and
imports no GUI toolkit (issue 6, "leave out what a scene does not need").

What the engine exposes and this test relies on: `shape_kind` picks the contact kernels
once at construction (the only dispatch to tablet_tablet / tablet_plane / tablet_drum);
the rim columns of the contact counts can only be filled by the tablet kernels; and
`liquid_on` / `liquid_stage_runs` / `liquid_capacity` say whether the liquid stage 3b
exists, how often it ran and how much bridge state it holds.
"""
import subprocess
import sys

CODE = r'''
import sys
import numpy as np
from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation

def drum(shape, dims):
    return Simulation(load_scene(f"""
[run]
dt = 2e-5
[particles]
shape = "{shape}"
diameter = 0.008
{dims}
count = 60
[drum]
diameter = 0.12
width = 0.03
speed_rpm = 20
"""))

sphere = drum("sphere", "")
tablet = drum("tablet", "center_thickness = 0.0051\nedge_thickness = 0.0032")
rims = 0
contacts = 0
for _ in range(100):
    sphere.run(100)
    c = np.asarray(sphere.engine.counts())
    rims += int(c[1] + c[2] + c[4])          # rim-patch, rim-rim, wall rim: tablet kernels only
    contacts += int(c[0] + c[3])
assert contacts > 0, "the bed never touched anything: the test would prove nothing"
assert rims == 0, rims
assert sphere.engine.pair_kernel != tablet.engine.pair_kernel
assert sphere.count_columns == ("particle-particle patch-patch", "particle-wall patch")
eng = sphere.engine
# the liquid model is built in, but this scene has no [liquid]: no stage, no state, no runs
assert not eng.liquid_on and eng.liquid_stage_runs == 0 and eng.liquid_capacity == 0
text = sphere.explain()
stages = text.split("not run:")[0]
assert "sphere_sphere" in stages and "tablet_" not in stages and "liquid" not in stages.lower(), text
assert "liquid bridges" in text.split("not run:")[1] and "tablet geometry" in text.split("not run:")[1]
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("PySide6", "vtk", "vtkmodules", "pyqtgraph", "shiboken6")
             or m.startswith("pancoat.ui"))
assert not bad, bad
print("ok", contacts)
'''


def test_dry_sphere_drum_runs_no_liquid_or_tablet_code_and_imports_no_gui():
    # a fresh interpreter, so nothing another test imported is counted
    r = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ok")
