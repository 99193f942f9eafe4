"""Build the sdist and wheel, install the wheel in a fresh venv, run a tiny scene.

``make wheel-smoke`` (and CI, after ``make test``) runs this from the repository root::

    python packaging/wheel_smoke.py [--dist DIR] [--keep] [--venv DIR]

1. ``python -m build``: the sdist, then the wheel built *from the unpacked sdist*, so a
   file the sdist forgets breaks the build here.
2. The sdist holds the Cython sources (.pyx/.pxd) and setup.py; the wheel holds the
   compiled core (the .so extension modules) and no test or build leftovers.
3. A fresh venv (no access to this tree) installs the wheel from ``dist/``; from an
   empty folder ``pancoat --version``, ``pancoat run`` on a 20-tablet drum,
   ``pancoat info`` and, when the installed CLI has it, ``pancoat gui --help`` work.
   The installed run must not import Dask, Qt or VTK, and the wheel's core is built for
   any x86-64 (``PANCOAT_ARCH=portable``), not for this machine's instruction set.
   With ``--venv DIR`` that venv is made at DIR (replacing what is there) and kept:
   ``make test-portable`` adds pytest to it and runs the core tests against the wheel.
4. ``pancoat --help`` and ``pancoat COMMAND --help`` of every subcommand work from the
   installed wheel.
5. No module in the wheel refers to a source file the wheel does not contain: every
   repository path a module names (``core/_engine.pyx``, ``app/cli.py``, ...) is in the
   wheel under ``pancoat/``; none names the repository's packaging/, benchmarks/ or
   tests/ files or a path above the package (../name); every ``pancoat.*`` module a module
   imports (or runs with ``-m``) is in the wheel.

Each phase prints its wall time.  Exit status 0 when all passed, 1 otherwise.
"""
from __future__ import annotations

import argparse
import ast
import glob
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
import zipfile

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))

TINY = """
[run]
duration = 0.02
output_interval = 0.005
[particles]
shape = "tablet"
diameter = 0.008
center_thickness = 0.0051
edge_thickness = 0.0032
count = 20
[drum]
diameter = 0.1
width = 0.03
speed_rpm = 10
settle_time = 0.0
"""
SDIST_MUST = ("setup.py", "pyproject.toml", "README.md", "core/_engine.pyx", "core/_laws.pxd",
              "core/contact/_probe.pyx", "core/_spray.pyx", "core/contact/_tablet.pxd", "core/contact/_sphere.pxd",
              "core/contact/_types.pxd", "app/cli.py", "core/scene.py", "benchmarks/variants.py",
              "benchmarks/peers/run_peers.py", "benchmarks/peers/liggghts/in.drum")
WHEEL_MUST_PREFIX = ("pancoat/core/_engine.", "pancoat/core/contact/_probe.", "pancoat/core/_spray.")
NOT_IMPORTED = ("dask", "distributed", "PySide6", "vtk", "vtkmodules", "pyqtgraph")


class Failed(RuntimeError):
    pass


#: a repository path in a module's text: folder/.../file.ext
REPO_PATH = re.compile(r"(?<![\w./-])((?:app|core|ui|resources|packaging|benchmarks|tests)/[\w./-]*?"
                       r"\.(?:py|pyx|pxd|toml|json|spec|sh|c))\b")
#: a relative path that climbs out of the tree it is in (../name)
PARENT_PATH = re.compile(r"(?:\.\./)+\w+")
#: where the repository's package folders land in the wheel (setup.py's package_dir)
WHEEL_DIR = {"app": "pancoat", "core": "pancoat/core", "ui": "pancoat/ui", "resources": "pancoat/resources"}
MODULE_NAME = re.compile(r"-m\s+(pancoat(?:\.\w+)+)|[\"'](pancoat(?:\.\w+)+)[\"']")


def wheel_modules(wnames) -> set[str]:
    """Dotted names of the modules and packages in the wheel."""
    mods = set()
    for n in wnames:
        if n.startswith("pancoat/") and n.endswith((".py", ".so", ".pyd")):
            stem = n.rsplit(".", 1)[0] if n.endswith(".py") else n.split(".", 1)[0]
            parts = stem.split("/")
            mods.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return mods


def dangling_references(texts: dict[str, str], wnames) -> list[str]:
    """What the wheel's modules (name -> text) refer to that the wheel lacks: repository
    paths, relative paths that climb above the package, pancoat modules."""
    have = set(wnames)
    mods = wheel_modules(wnames)
    bad = []
    for name, text in texts.items():
        for up in sorted(set(PARENT_PATH.findall(text))):
            bad.append(f"{name}: names {up}..., a path above the package")
        for path in sorted(set(REPO_PATH.findall(text))):
            top, rest = path.split("/", 1)
            if top not in WHEEL_DIR or f"{WHEEL_DIR[top]}/{rest}" not in have:
                bad.append(f"{name}: names {path}, not in the wheel")
        wanted = set()
        if name.endswith(".py"):
            try:
                tree = ast.parse(text)
            except SyntaxError as e:
                bad.append(f"{name}: does not parse ({e})")
                continue
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    wanted |= {a.name for a in node.names}
                elif isinstance(node, ast.ImportFrom):
                    # a relative import from the module's own package (pancoat/x/y.py: pancoat.x)
                    pkg = name[:-3].split("/")[:-1]
                    base = ".".join(pkg[:len(pkg) - node.level + 1]) if node.level else ""
                    module = ".".join(p for p in (base, node.module or "") if p)
                    if not module:
                        continue
                    node.module = module
                    wanted.add(node.module)
                    # from pancoat import x: x is a module or a dunder of pancoat's
                    # __init__ (__version__)
                    wanted |= {f"{node.module}.{a.name}" for a in node.names if not a.name.startswith("__")}
        for m in MODULE_NAME.findall(text):
            wanted.add(m[0] or m[1])
        for m in sorted(w for w in wanted if w == "pancoat" or w.startswith("pancoat.")):
            # a dotted name may end in an attribute (pancoat.core.scene.load_scene), which
            # from-imports (from pancoat.core.scene import load_scene) give too
            if m != "pancoat" and not any(m == x or m.startswith(x + ".") for x in mods if x != "pancoat"):
                bad.append(f"{name}: imports {m}, not in the wheel")
    return bad


def run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        raise Failed(f"{' '.join(map(str, cmd))} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r


def phase(name, t0):
    dt = time.monotonic() - t0
    print(f"wheel-smoke: {name}: {dt:.1f} s", flush=True)
    return time.monotonic()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dist", default=os.path.join(ROOT, "dist"), help="where the sdist and wheel go")
    ap.add_argument("--keep", action="store_true", help="keep the fresh venv (its path is printed)")
    ap.add_argument("--venv", help="make the fresh venv here (replacing what is there) and keep it")
    args = ap.parse_args(argv)
    start = t0 = time.monotonic()
    work = tempfile.mkdtemp(prefix="pancoat-wheel-smoke-")
    try:
        for old in glob.glob(os.path.join(args.dist, "pancoat-*")):
            os.remove(old)
        # a wheel travels: built for any x86-64 (setup.py's PANCOAT_ARCH), checked below,
        # and plain (the profile-guided layout is make's, for this machine's own build)
        # (--no-isolation: the build requirements are those make setup installed from
        # pyproject.toml's build-system table, so no second download of them)
        run([sys.executable, "-m", "build", "--no-isolation", "--outdir", args.dist, ROOT],
            env={**{k: v for k, v in os.environ.items() if k != "PANCOAT_PGO"}, "PANCOAT_ARCH": "portable"})
        sdists = glob.glob(os.path.join(args.dist, "pancoat-*.tar.gz"))
        wheels = glob.glob(os.path.join(args.dist, "pancoat-*.whl"))
        if len(sdists) != 1 or len(wheels) != 1:
            raise Failed(f"expected one sdist and one wheel in {args.dist}, found {sdists + wheels}")
        t0 = phase(f"python -m build (sdist, then the wheel from it) -> {os.path.basename(wheels[0])}", t0)

        with tarfile.open(sdists[0]) as tf:
            names = {n.split("/", 1)[1] for n in tf.getnames() if "/" in n}
        missing = [m for m in SDIST_MUST if m not in names]
        if missing:
            raise Failed(f"the sdist lacks {missing}")
        with zipfile.ZipFile(wheels[0]) as zf:
            wnames = zf.namelist()
        for prefix in WHEEL_MUST_PREFIX:
            if not any(n.startswith(prefix) and (n.endswith(".so") or n.endswith(".pyd")) for n in wnames):
                raise Failed(f"the wheel has no compiled {prefix}*.so")
        leftovers = [n for n in wnames if n.startswith(("tests/", "build/", "benchmarks/")) or n.endswith(".c")]
        if leftovers:
            raise Failed(f"the wheel carries build or test files: {leftovers[:5]}")
        if not any(n.endswith("entry_points.txt") for n in wnames):
            raise Failed("the wheel has no entry_points.txt (no pancoat command)")
        with zipfile.ZipFile(wheels[0]) as zf:
            texts = {n: zf.read(n).decode("utf-8", "replace") for n in wnames
                     if n.endswith((".py", ".pyx", ".pxd"))}
        dangling = dangling_references(texts, wnames)
        if dangling:
            raise Failed("modules of the wheel refer to what it does not contain:\n  " + "\n  ".join(dangling))
        t0 = phase(f"contents: sdist {len(names)} files with .pyx/.pxd; wheel {len(wnames)} files with the compiled core, "
                   f"{len(texts)} modules referring to nothing outside it", t0)

        venv = os.path.abspath(args.venv) if args.venv else os.path.join(work, "venv")
        if args.venv:
            shutil.rmtree(venv, ignore_errors=True)
        run([sys.executable, "-m", "venv", venv])
        vpy = os.path.join(venv, "bin", "python")
        run([vpy, "-m", "pip", "install", "-q", wheels[0]])
        t0 = phase("fresh venv + pip install the wheel", t0)

        scratch = os.path.join(work, "scratch")
        os.makedirs(scratch)
        scene = os.path.join(scratch, "tiny.toml")
        with open(scene, "w") as f:
            f.write(TINY)
        exe = os.path.join(venv, "bin", "pancoat")
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        version = run([exe, "--version"], cwd=scratch, env=env).stdout.strip()
        where = run([vpy, "-c", "import pancoat, pancoat.core._engine as e; print(pancoat.__file__); print(e.__file__);"
                     " print(e.INSTRUCTION_SET)"], cwd=scratch, env=env).stdout.split("\n")
        if not all(os.path.join(venv, "") in w for w in where[:2]):
            raise Failed(f"pancoat was imported from outside the fresh venv: {where[:2]}")
        if where[2] != "baseline":
            raise Failed(f"the wheel's core is built for {where[2]!r}, not for any x86-64 (PANCOAT_ARCH=portable)")
        code = ("import sys\nfrom pancoat.cli import main\n"
                f"rc = main(['run', {scene!r}, '-o', 'tiny.h5', '--quiet'])\n"
                f"bad = [m for m in sys.modules if m.split('.')[0] in {NOT_IMPORTED!r}]\n"
                "print('IMPORTED', bad)\nsys.exit(rc or (1 if bad else 0))\n")
        r = run([vpy, "-c", code], cwd=scratch, env=env)
        info = run([exe, "info", "tiny.h5"], cwd=scratch, env=env).stdout
        if "complete = True" not in info:
            raise Failed(f"pancoat info does not report a complete run:\n{info}")
        commands = run([vpy, "-c", "import argparse\nfrom pancoat.cli import build_parser\n"
                        "print(*[a for act in build_parser()._actions if isinstance(act, argparse._SubParsersAction)"
                        " for a in act.choices])"], cwd=scratch, env=env).stdout.split()
        # the bundled scenes travel in the wheel (pancoat study and the GUI's default scene)
        bundled = run([vpy, "-c", "import pancoat.resources as r; print(len(list(r.SCENES.glob('*.toml'))),"
                       " (r.SCENES / 'default.toml').is_file())"], cwd=scratch, env=env).stdout.split()
        if len(bundled) != 2 or int(bundled[0]) < 10 or bundled[1] != "True":
            raise Failed(f"the wheel lacks the bundled scenes (pancoat.resources): {bundled}")
        if len(commands) < 5:
            raise Failed(f"the installed CLI lists only these subcommands: {commands}")
        for cmd in [[]] + [[c] for c in commands]:
            out = run([exe, *cmd, "--help"], cwd=scratch, env=env).stdout
            if not out.startswith("usage:"):
                raise Failed(f"pancoat {' '.join(cmd + ['--help'])} printed no usage:\n{out[:500]}")
        t0 = phase(f"{version}: pancoat run (20 tablets, 0.02 s) + info ok, no Dask/Qt/VTK imported; "
                   f"--help of pancoat and of its {len(commands)} subcommands ok", t0)
    except Failed as e:
        print(f"wheel-smoke: FAILED: {e}", file=sys.stderr)
        return 1
    finally:
        if args.keep:
            print(f"wheel-smoke: kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    print(f"wheel-smoke: passed in {time.monotonic() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
