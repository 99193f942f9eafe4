"""What every test may rely on: the compiled core is built, the scene factories
(tests/factories.py) as fixtures, and the ``gui`` marker on the tests under tests/ui."""
import importlib
import os
from pathlib import Path

# An OpenMP thread waiting at a barrier sleeps instead of spinning.  make test runs two
# pytest workers on two cores, so a test's second engine thread shares a core with the
# other worker, and spinning threads took the 2-thread capsule drum (validation/
# test_capsule.py) 180 s of CPU instead of 30.  No result depends on it (the threads'
# order of reduction is fixed).  Set here, before the core (and libgomp) is loaded; the
# `pancoat` subprocesses of the tests inherit it.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest

import factories

#: the extensions setup.py compiles; without them most of the suite cannot run at all
COMPILED = ("pancoat.core._engine", "pancoat.core.contact._probe", "pancoat.core._spray")
UI = Path(__file__).resolve().parent / "ui"


def pytest_configure(config):
    """A compiled core that is missing (or does not load) stops the run with one clear
    line, rather than failing (or skipping) test by test.  pytest-xdist hands the files
    out in the order of pytest_collection_modifyitems below, not by number of tests."""
    if getattr(config.option, "loadscopereorder", False):
        config.option.loadscopereorder = False
    for name in COMPILED:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise pytest.UsageError(f"the compiled core is not built ({name}: {err}): run make build")


@pytest.hookimpl(wrapper=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        if UI in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.gui)
    result = yield
    # Of the tests left after -m/-k: the files holding slow tests first, then the others,
    # each group by number of tests as xdist orders them (each file keeps its order).
    # `--dist loadfile` gives a worker a whole file at a time, and a long file handed out
    # last leaves the other core idle until it ends (test_restart.py's one 60 s test,
    # which has the fewest tests, did for a minute).
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    count = {}
    for item in items:
        count[item.path] = count.get(item.path, 0) + 1
    items.sort(key=lambda item: (item.path not in slow, -count[item.path]))
    return result


@pytest.fixture
def make_scene(tmp_path):
    """Write a scene into tmp_path: ``make_scene(name="scene.toml", **factories.scene_toml
    keywords)`` returns its path."""
    def make(name="scene.toml", **kw):
        return factories.write_scene(tmp_path / name, **kw)
    return make
