"""The layers of pancoat and what each may import.

- ``pancoat.core`` (core/) computes: it imports none of the command modules of app/
  (``pancoat.cli``, ``pancoat.sweep``, ...), nothing of ``pancoat.ui``, and no GUI,
  plotting or cluster library (Qt, VTK, pyqtgraph, matplotlib, Dask).  Checked twice:
  statically, every import statement in its sources (including the ones inside
  functions, which a run would reach only on some paths), and dynamically, by importing
  every core module in a fresh interpreter and looking at ``sys.modules``.
- ``pancoat.ui`` (ui/) uses only the public API of ``pancoat.core``: *public* means a
  module of ``pancoat.core`` whose dotted name has no part starting with ``_`` and is
  not the compiled contact kernels' ``pancoat.core.contact`` package, and a name (an
  imported one, or an attribute of an imported core module) that does not start with
  ``_``.  It imports none of the command modules of app/ either; ``pancoat.__version__``
  and the bundled data (``pancoat.resources``) are allowed.
"""
import ast
import json
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pancoat
import pancoat.core
import pancoat.ui

#: libraries the core never imports (top-level package names)
GUI_AND_PLOTS = ("PySide6", "shiboken6", "vtk", "vtkmodules", "pyqtgraph", "matplotlib", "dask", "distributed")
#: pancoat's own modules that are neither a command nor the layers checked here
PACKAGE_PLUMBING = ("_version",)


def _app_modules() -> set:
    """The top-level modules of app/: ``pancoat.cli``, ``pancoat.sweep``, ..."""
    names = {m.name for m in pkgutil.iter_modules(pancoat.__path__) if not m.ispkg}
    names -= set(PACKAGE_PLUMBING) | {"__main__"}
    return {f"pancoat.{n}" for n in names}


def _sources(package) -> list[Path]:
    files = []
    for root in package.__path__:
        files += sorted(Path(root).rglob("*.py"))
    return files


def _module_name(path: Path, package) -> str:
    for root in package.__path__:
        try:
            rel = path.relative_to(root).with_suffix("")
        except ValueError:
            continue
        parts = [p for p in rel.parts if p != "__init__"]
        return ".".join([package.__name__, *parts])
    raise ValueError(path)


def imports_of(source: str, module: str, is_package: bool = False) -> list[tuple[str, tuple, int]]:
    """Every import in ``source`` as (absolute module, imported names, line), relative
    imports resolved against ``module``; ``import a.b`` gives ("a.b", ()).

    ``from pancoat.core import analysis`` gives ("pancoat.core", ("analysis",)): whether
    a name is a submodule is decided by the caller.
    """
    base = module.split(".") if is_package else module.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(a.name, (), node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[:len(base) - (node.level - 1)]
                target = ".".join(anchor + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((target, tuple(a.name for a in node.names), node.lineno))
    return out


def _targets(target: str, names: tuple) -> list[str]:
    """The modules an import may load: the target and, for ``from pkg import x``, pkg.x."""
    return [target] + [f"{target}.{n}" for n in names if n != "*"]


def _is_forbidden_for_core(mod: str, app: set) -> bool:
    top = mod.split(".")[0]
    return (top in GUI_AND_PLOTS or mod == "pancoat.ui" or mod.startswith("pancoat.ui.")
            or any(mod == a or mod.startswith(a + ".") for a in app))


def core_violations(source: str, module: str, app: set, is_package: bool = False) -> list[str]:
    bad = []
    for target, names, line in imports_of(source, module, is_package):
        mod = next((m for m in _targets(target, names) if _is_forbidden_for_core(m, app)), None)
        if mod is not None:
            bad.append(f"{module}:{line}: imports {mod}")
    return bad


def _private_core_module(mod: str) -> bool:
    parts = mod.split(".")
    return (mod.startswith("pancoat.core.contact") or mod == "pancoat.core.contact"
            or any(p.startswith("_") for p in parts[2:]))


def ui_violations(source: str, module: str, app: set, core_modules: set, is_package: bool = False) -> list[str]:
    """Imports of ``source`` (a ui module) that reach past pancoat.core's public API or
    into the command modules; attribute uses ``core_module._name`` too."""
    bad, aliases = [], {}
    tree = ast.parse(source)
    for target, names, line in imports_of(source, module, is_package):
        mod = next((m for m in _targets(target, names) if any(m == a or m.startswith(a + ".") for a in app)), None)
        if mod is not None:
            bad.append(f"{module}:{line}: imports the command module {mod}")
        if target == "pancoat.core" or target.startswith("pancoat.core."):
            if _private_core_module(target):
                bad.append(f"{module}:{line}: imports the private module {target}")
            for n in names:
                sub = f"{target}.{n}"
                if n.startswith("_") or (sub in core_modules and _private_core_module(sub)):
                    bad.append(f"{module}:{line}: imports the private name {sub}")
    # the local names bound to core modules: `from pancoat.core import analysis`,
    # `import pancoat.core.scene as scene`
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pancoat.core"):
            for a in node.names:
                if f"{node.module}.{a.name}" in core_modules:
                    aliases[a.asname or a.name] = f"{node.module}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.asname and a.name.startswith("pancoat.core"):
                    aliases[a.asname] = a.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and node.attr.startswith("_") and not node.attr.startswith("__")):
            bad.append(f"{module}:{node.lineno}: uses the private {aliases[node.value.id]}.{node.attr}")
    return bad


def _core_module_names() -> set:
    names = {"pancoat.core"}
    for m in pkgutil.walk_packages(pancoat.core.__path__, "pancoat.core."):
        names.add(m.name)
    return names


# ----------------------------------------------------------------- the checkers can fail
def test_the_checks_see_a_violation_where_there_is_one():
    """The detectors flag what they are meant to (also inside functions and through
    relative imports), so an empty result below means something."""
    app = {"pancoat.cli", "pancoat.sweep"}
    src = ("import numpy as np\n"
           "def f():\n"
           "    import matplotlib.pyplot as plt\n"
           "    from pancoat import sweep\n"
           "    from ..ui.worker import SimWorker\n"
           "    from PySide6.QtCore import QObject\n")
    bad = core_violations(src, "pancoat.core.example", app)
    assert [b.split(": imports ")[1] for b in bad] == ["matplotlib.pyplot", "pancoat.sweep", "pancoat.ui.worker",
                                                     "PySide6.QtCore"]
    assert core_violations("import numpy\nfrom .scene import load_scene\n", "pancoat.core.example", app) == []
    core = {"pancoat.core", "pancoat.core.analysis", "pancoat.core._engine", "pancoat.core.contact"}
    src = ("from pancoat.core import analysis, _engine\n"
           "from pancoat.core.scene import _err, load_scene\n"
           "from pancoat.core.contact import _tablet\n"
           "from pancoat.cli import main\n"
           "x = analysis._private_helper(1)\n"
           "y = analysis.analyze\n")
    bad = ui_violations(src, "pancoat.ui.example", app, core)
    assert len(bad) == 6, bad
    assert ui_violations("from pancoat.core import analysis\nfrom pancoat import __version__\n"
                         "analysis.analyze\n", "pancoat.ui.example", app, core) == []


# ---------------------------------------------------------------------- the contracts
def test_core_sources_import_no_command_ui_gui_or_plot_module():
    app = _app_modules()
    assert {"pancoat.cli", "pancoat.sweep", "pancoat.study"} <= app
    files = _sources(pancoat.core)
    assert len(files) >= 8
    bad = []
    for path in files:
        mod = _module_name(path, pancoat.core)
        bad += core_violations(path.read_text(encoding="utf-8"), mod, app, path.name == "__init__.py")
    assert bad == []


def test_compiled_core_sources_import_no_python_above_them():
    """The Cython sources (_engine.pyx, contact/*.pyx, *.pxd) import or cimport only
    the standard library, numpy, cython and the core's own kernels."""
    allowed = ("libc", "libcpp", "cpython", "cython", "numpy", "openmp", "pancoat.core", "math", "time", "os")
    files = []
    for root in pancoat.core.__path__:
        files += sorted(Path(root).rglob("*.pyx")) + sorted(Path(root).rglob("*.pxd"))
    if not files:                       # an installed wheel ships no Cython sources
        return
    pattern = re.compile(r"^\s*(?:from\s+(\.*[\w.]*)\s+c?import|c?import\s+([\w.]+))", re.M)
    bad = []
    for path in files:
        for m in pattern.finditer(path.read_text(encoding="utf-8")):
            mod = m.group(1) or m.group(2)
            if mod.startswith(".") or any(mod == a or mod.startswith(a + ".") for a in allowed):
                continue
            bad.append(f"{path.name}: {mod}")
    assert bad == []


def test_importing_every_core_module_loads_no_command_ui_gui_or_plot_module():
    code = ("import importlib, json, pkgutil, sys\n"
            "import pancoat.core\n"
            "mods = [m.name for m in pkgutil.walk_packages(pancoat.core.__path__, 'pancoat.core.')]\n"
            "for m in mods:\n"
            "    importlib.import_module(m)\n"
            "print(json.dumps(dict(imported=mods, loaded=sorted(sys.modules))))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert {"pancoat.core._engine", "pancoat.core.simulation", "pancoat.core.runner"} <= set(out["imported"])
    app = _app_modules()
    loaded = [m for m in out["loaded"] if _is_forbidden_for_core(m, app)]
    assert loaded == []


def test_ui_uses_only_the_public_core_api():
    app, core = _app_modules(), _core_module_names()
    files = _sources(pancoat.ui)
    assert len(files) >= 5
    bad = []
    for path in files:
        mod = _module_name(path, pancoat.ui)
        bad += ui_violations(path.read_text(encoding="utf-8"), mod, app, core, path.name == "__init__.py")
    assert bad == []
