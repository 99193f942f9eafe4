"""Scene factories and helpers shared by the test files (importable as ``factories``:
pyproject.toml puts tests/ on the path; tests/conftest.py wraps them as fixtures).

A test states its scene as keyword arguments, one dict per TOML table, instead of a
copied block of TOML: ``scene_toml(particles=TABLET_8MM | {"count": 20}, drum={...})``.
Values are Python values written as TOML (floats by ``repr``, so they read back to the
same double); ``raw("...")`` is written as it stands (an inline table, a value a test
wants verbatim).
"""
import os
import subprocess
import sys
from pathlib import Path

#: the repository's root and its bundled scenes (tests do not depend on the working directory)
ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "resources" / "scenes"

#: particle tables used across the suite
TABLET_8MM = {"shape": "tablet", "diameter": 0.008, "center_thickness": 0.0051, "edge_thickness": 0.0032}
#: the 420 mg tablet of the dissertation's Table 4.1 (L1, L2, L3 = 3.3, 5.1, 10.5 mm)
TABLET_420MG = {"shape": "tablet", "diameter": 0.0105, "center_thickness": 0.0051, "edge_thickness": 0.0033}
#: a floor at z = 0 facing up
FLOOR = {"point": [0, 0, 0], "normal": [0, 0, 1]}


def sphere(diameter):
    """A [particles] table of spheres."""
    return {"shape": "sphere", "diameter": diameter}


class raw(str):
    """A TOML value written verbatim."""


def toml_value(v):
    if isinstance(v, raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if hasattr(v, "tolist"):                  # a numpy scalar or array
        return toml_value(v.tolist())
    raise TypeError(f"no TOML form for {v!r}")


def table(name, keys, array=False):
    head = f"[[{name}]]" if array else f"[{name}]"
    return head + "\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in keys.items())


def scene_toml(*, gravity=None, bodies=(), **tables):
    """The TOML text of a scene: ``gravity`` first (a top-level key must precede the
    tables), then one ``[name]`` per keyword whose value is a dict (in the order given;
    None leaves the table out), then one ``[[body]]`` per dict in ``bodies``."""
    text = "" if gravity is None else f"gravity = {toml_value(gravity)}\n"
    for name, keys in tables.items():
        if keys is not None:
            text += table(name, keys)
    for b in bodies:
        text += table("body", b, array=True)
    return text


def write_scene(path, **kw):
    """Write ``scene_toml(**kw)`` to the file ``path``; return it as a Path."""
    path = Path(path)
    path.write_text(scene_toml(**kw))
    return path


def pancoat(*args, **kw):
    """Run the ``pancoat`` command in a fresh interpreter; the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "pancoat", *args], capture_output=True, text=True, **kw)


def scene_path(name):
    """A bundled scene's path (resources/scenes/NAME), as a string."""
    return os.fspath(SCENES / name)
