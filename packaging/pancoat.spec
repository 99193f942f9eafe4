# PyInstaller spec of the one-folder desktop build: `make bundle` runs
#   pyinstaller --noconfirm --distpath dist/bundle --workpath build/pyinstaller packaging/pancoat.spec
# and leaves dist/bundle/pancoat/ (the executable dist/bundle/pancoat/pancoat starts the
# GUI; `pancoat run ...` etc. work through it too).  It takes the compiled core built in
# place by `make build`, and Qt, VTK and pyqtgraph (the gui extra) through PyInstaller's
# hooks.
import os
import shutil
import sys

from PyInstaller.utils.hooks import collect_submodules

ROOT = os.path.abspath(os.path.join(SPECPATH, ".."))


def stage_package():
    """Lay the package out as it installs (setup.py's package_dir: app/ -> pancoat,
    core/ -> pancoat/core, ui/ -> pancoat/ui), with the compiled core built in place.

    PyInstaller finds modules on sys.path; the editable install of `make setup` maps
    the folders through an import hook it cannot follow, so the bundle is collected
    from this copy instead.
    """
    stage = os.path.join(ROOT, "build", "pyinstaller", "src")
    pkg = os.path.join(stage, "pancoat")
    shutil.rmtree(stage, ignore_errors=True)
    skip = shutil.ignore_patterns("*.c", "__pycache__", "*.pyc")
    shutil.copytree(os.path.join(ROOT, "app"), pkg, ignore=skip)
    shutil.copytree(os.path.join(ROOT, "core"), os.path.join(pkg, "core"), ignore=skip)
    shutil.copytree(os.path.join(ROOT, "ui"), os.path.join(pkg, "ui"), ignore=skip)
    return stage


STAGE = stage_package()
sys.path.insert(0, STAGE)

# pancoat's modules are imported lazily by the CLI (inside the subcommands), so name
# them all; the sweep's Dask plugins stay out (the desktop build has no Dask).
hidden = [m for m in collect_submodules("pancoat") if m != "pancoat._dask_plugins"]

# The bundled scenes where the code looks for them from its own file: app/study.py takes
# <its folder>/../resources (in the repo the root; frozen <bundle>/resources), ui/form.py
# <its folder>/../resources (in the repo the root; frozen <bundle>/pancoat/resources).
datas = [
    (os.path.join(ROOT, "resources", "scenes"), os.path.join("resources", "scenes")),
    (os.path.join(ROOT, "resources", "scenes"), os.path.join("pancoat", "resources", "scenes")),
    (os.path.join(ROOT, "resources", "icons"), os.path.join("resources", "icons")),
    (os.path.join(ROOT, "packaging", "pancoat.desktop"), "."),
]

a = Analysis(
    [os.path.join(SPECPATH, "pancoat_gui.py")],
    pathex=[STAGE],
    binaries=[],
    datas=datas,
    hiddenimports=hidden,
    hookspath=[],
    runtime_hooks=[],
    # what a desktop user never needs: the sweep's cluster, the test tools, Tk
    excludes=["dask", "distributed", "pytest", "tkinter", "IPython"],
    noarchive=False,
)
pyz = PYZ(a.pure)
exe = EXE(
    pyz,
    a.scripts,
    [],
    exclude_binaries=True,
    name="pancoat",
    # Linux takes the icon from the .desktop entry; Windows/macOS convert the PNG (Pillow)
    icon=None if sys.platform.startswith("linux") else os.path.join(ROOT, "resources", "icons", "pancoat.png"),
    console=True,          # Linux ignores it; keeps the CLI subcommands' output on Windows
    strip=False,
    upx=False,
)
coll = COLLECT(exe, a.binaries, a.datas, strip=False, upx=False, name="pancoat")
