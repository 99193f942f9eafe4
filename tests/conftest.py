"""What every test may rely on: the compiled core is built, the scene factories
(tests/factories.py) as fixtures, and the ``gui`` marker on the tests under tests/ui."""
import importlib
from pathlib import Path

import pytest

import factories

#: the extensions setup.py compiles; without them most of the suite cannot run at all
COMPILED = ("pancoat.core._engine", "pancoat.core.contact._probe", "pancoat.core._spray")
UI = Path(__file__).resolve().parent / "ui"


def pytest_configure(config):
    """A compiled core that is missing (or does not load) stops the run with one clear
    line, rather than failing (or skipping) test by test."""
    for name in COMPILED:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise pytest.UsageError(f"the compiled core is not built ({name}: {err}): run make build")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if UI in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.gui)


@pytest.fixture
def make_scene(tmp_path):
    """Write a scene into tmp_path: ``make_scene(name="scene.toml", **factories.scene_toml
    keywords)`` returns its path."""
    def make(name="scene.toml", **kw):
        return factories.write_scene(tmp_path / name, **kw)
    return make
