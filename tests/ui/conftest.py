"""GUI tests run without a display: Qt's offscreen platform, VTK's EGL/OSMesa window."""
import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import pytest  # noqa: E402

# Without the gui extra these tests cannot be collected: skip them all, saying why
# (`make test` installs the extra, so there they always run).
for _name in ("PySide6", "vtk", "pyqtgraph"):
    try:
        __import__(_name)
    except ImportError:
        pytest.skip(f"the gui extra is not installed ({_name}): pip install -e '.[gui]'", allow_module_level=True)

from factories import scene_toml, sphere  # noqa: E402
from pancoat.core.io import RunWriter  # noqa: E402
from pancoat.core.runner import run_chunks  # noqa: E402
from pancoat.core.scene import load_scene  # noqa: E402
from pancoat.core.simulation import Simulation  # noqa: E402


def spheres(duration):
    """70 soft 8 mm spheres in a 12 cm drum: a free surface the analysis can fit (it needs
    >= 50 particles) at ~0.4 s simulated per wall second on a shared machine."""
    return scene_toml(run={"duration": duration, "output_interval": 0.02}, material={"loading_stiffness": 2000.0},
                      particles=sphere(0.008) | {"count": 70},
                      drum={"diameter": 0.12, "width": 0.025, "speed_rpm": 20, "settle_time": 0.1})


@pytest.fixture
def sphere_scene_file(tmp_path):
    p = tmp_path / "spheres.toml"
    p.write_text(spheres(30.0))
    return p


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory):
    """A complete run (0.1 s settling, 0.6 s turning) of the sphere scene, written through the core API."""
    from pancoat import __version__
    out = tmp_path_factory.mktemp("run") / "spheres.h5"
    sim = Simulation(load_scene(spheres(0.6)))
    w = RunWriter(out, sim, __version__)
    for _ in run_chunks(sim, w):
        pass
    w.close(complete=True)
    return out


@pytest.fixture
def window(qtbot, tmp_path):
    from pancoat.ui.main_window import MainWindow
    win = MainWindow(output=str(tmp_path / "gui.h5"))
    win.headless_exit = True          # errors go to the status line, not a modal dialog
    qtbot.addWidget(win)
    win.show()
    yield win
    win.close()
