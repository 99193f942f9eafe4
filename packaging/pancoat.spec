# PyInstaller spec of the one-folder desktop build: `make bundle` runs
#   pyinstaller --noconfirm --distpath dist/bundle --workpath build/pyinstaller packaging/pancoat.spec
# and leaves dist/bundle/pancoat/ (the executable dist/bundle/pancoat/pancoat starts the
# GUI; `pancoat run ...` etc. work through it too).  Build it from the installed
# package (`make setup build` with the gui and bundle extras): PyInstaller collects the
# compiled core (.so), Qt, VTK and pyqtgraph through its hooks.
import os
import sys

from PyInstaller.utils.hooks import collect_submodules

ROOT = os.path.abspath(os.path.join(SPECPATH, ".."))

# pancoat's modules are imported lazily by the CLI (inside the subcommands), so name
# them all; the sweep's Dask plugins stay out (the desktop build has no Dask).
hidden = [m for m in collect_submodules("pancoat") if m != "pancoat._dask_plugins"]

datas = [
    (os.path.join(ROOT, "resources", "scenes"), os.path.join("resources", "scenes")),
    (os.path.join(ROOT, "resources", "icons"), os.path.join("resources", "icons")),
    (os.path.join(ROOT, "packaging", "pancoat.desktop"), "."),
]

a = Analysis(
    [os.path.join(SPECPATH, "pancoat_gui.py")],
    pathex=[],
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
