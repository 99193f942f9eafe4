"""Build the sdist and wheel, install the wheel in a fresh venv, run a tiny scene.

``make wheel-smoke`` (and CI, after ``make test``) runs this from the repository root::

    python packaging/wheel_smoke.py [--dist DIR] [--keep]

1. ``python -m build``: the sdist, then the wheel built *from the unpacked sdist* in an
   isolated environment, so a file the sdist forgets breaks the build here.
2. The sdist holds the Cython sources (.pyx/.pxd) and setup.py; the wheel holds the
   compiled core (the .so extension modules) and no test or build leftovers.
3. A fresh venv (no access to this tree) installs the wheel from ``dist/``; from an
   empty folder ``pancoat --version``, ``pancoat run`` on a 20-tablet drum,
   ``pancoat info`` and, when the installed CLI has it, ``pancoat gui --help`` work.
   The installed run must not import Dask, Qt or VTK, and the wheel's core is built for
   any x86-64 (``PANCOAT_ARCH=portable``), not for this machine's instruction set.

Each phase prints its wall time.  Exit status 0 when all passed, 1 otherwise.
"""
from __future__ import annotations

import argparse
import glob
import os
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
              "core/contact/_probe.pyx", "core/contact/_tablet.pxd", "core/contact/_sphere.pxd",
              "core/contact/_types.pxd", "app/cli.py", "core/scene.py")
WHEEL_MUST_PREFIX = ("pancoat/core/_engine.", "pancoat/core/contact/_probe.")
NOT_IMPORTED = ("dask", "distributed", "PySide6", "vtk", "vtkmodules", "pyqtgraph")


class Failed(RuntimeError):
    pass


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
    args = ap.parse_args(argv)
    start = t0 = time.monotonic()
    work = tempfile.mkdtemp(prefix="pancoat-wheel-smoke-")
    try:
        for old in glob.glob(os.path.join(args.dist, "pancoat-*")):
            os.remove(old)
        # a wheel travels: built for any x86-64 (setup.py's PANCOAT_ARCH), checked below,
        # and plain (the profile-guided layout is make's, for this machine's own build)
        run([sys.executable, "-m", "build", "--outdir", args.dist, ROOT],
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
        leftovers = [n for n in wnames if n.startswith(("tests/", "build/")) or n.endswith(".c")]
        if leftovers:
            raise Failed(f"the wheel carries build or test files: {leftovers[:5]}")
        if not any(n.endswith("entry_points.txt") for n in wnames):
            raise Failed("the wheel has no entry_points.txt (no pancoat command)")
        t0 = phase(f"contents: sdist {len(names)} files with .pyx/.pxd; wheel {len(wnames)} files with the compiled core", t0)

        venv = os.path.join(work, "venv")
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
        gui = "no gui subcommand in this CLI yet"
        if "gui" in commands:
            run([exe, "gui", "--help"], cwd=scratch, env=env)
            gui = "pancoat gui --help ok"
        t0 = phase(f"{version}: pancoat run (20 tablets, 0.02 s) + info ok, no Dask/Qt/VTK imported; {gui}", t0)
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
