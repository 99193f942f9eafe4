"""Build of pancoat: one distribution, folders mapped into the ``pancoat`` namespace.

app/ -> pancoat, core/ -> pancoat.core, ui/ -> pancoat.ui.  Cython resolves cimports by
the dotted module name (``pancoat.core.contact._tablet``), which the mapped folders do
not spell on disk, so a shadow include tree ``build/cython-include/pancoat/core`` is
linked to ``core/`` before cythonizing.
"""
import os
import sys
import tempfile
import shutil
import subprocess

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup

HERE = os.path.dirname(os.path.abspath(__file__))
INCLUDE = os.path.join(HERE, "build", "cython-include")


def _shadow_include_tree():
    pkg = os.path.join(INCLUDE, "pancoat")
    os.makedirs(pkg, exist_ok=True)
    open(os.path.join(pkg, "__init__.pxd"), "a").close()
    link = os.path.join(pkg, "core")
    if os.path.lexists(link) and os.path.realpath(link) != os.path.join(HERE, "core"):
        os.remove(link)
    if not os.path.lexists(link):
        os.symlink(os.path.join(HERE, "core"), link)


def _openmp_flags():
    """-fopenmp if the C compiler accepts it; the build works without it."""
    if os.environ.get("PANCOAT_NO_OPENMP"):
        return []
    cc = os.environ.get("CC", "cc")
    tmp = tempfile.mkdtemp()
    try:
        src = os.path.join(tmp, "t.c")
        with open(src, "w") as f:
            f.write("#include <omp.h>\nint main(void){return omp_get_max_threads()>0?0:1;}\n")
        ok = subprocess.run([cc, "-fopenmp", src, "-o", os.path.join(tmp, "t")],
                            capture_output=True).returncode == 0
    except OSError:
        ok = False
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if not ok:
        print("pancoat: compiler has no OpenMP; building single-threaded", file=sys.stderr)
    return ["-fopenmp"] if ok else []


_shadow_include_tree()
omp = _openmp_flags()
compile_args = ["-O3", "-fno-math-errno", "-Wno-unused-function"] + omp
if os.environ.get("PANCOAT_PROFILE_BUILD"):
    compile_args.append("-g")


def ext(name, source):
    return Extension(name, [source], include_dirs=[numpy.get_include()],
                     extra_compile_args=compile_args, extra_link_args=omp,
                     define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")])


extensions = [
    ext("pancoat.core._engine", "core/_engine.pyx"),
    ext("pancoat.core.contact._probe", "core/contact/_probe.pyx"),
]
# PANCOAT_ONLY=_probe builds only the extensions whose name contains that text (handy
# while one kernel is being written); the default builds all.
if os.environ.get("PANCOAT_ONLY"):
    extensions = [e for e in extensions if os.environ["PANCOAT_ONLY"] in e.name]

setup(
    package_dir={"pancoat": "app", "pancoat.core": "core",
                 "pancoat.core.contact": "core/contact", "pancoat.ui": "ui",
                 "pancoat.resources": "resources"},
    packages=["pancoat", "pancoat.core", "pancoat.core.contact", "pancoat.ui", "pancoat.resources"],
    # the bundled scenes, sweeps and icons travel with the wheel (pancoat study, the GUI's
    # default scene and the desktop entry find them through pancoat.resources)
    package_data={"pancoat.core": ["*.pxd", "*.pyx"], "pancoat.core.contact": ["*.pxd", "*.pyx"],
                  "pancoat.resources": ["scenes/*.toml", "sweeps/*.toml", "icons/*"]},
    # the generated C goes into the sdist (as extension sources) but not into the wheel
    exclude_package_data={"pancoat.core": ["*.c"], "pancoat.core.contact": ["*.c"]},
    # PANCOAT_PROFILE_BUILD=1: #line directives and -g, so callgrind/perf attribute cost
    # to .pyx/.pxd lines (same optimisation level)
    ext_modules=cythonize(extensions, language_level=3, include_path=[INCLUDE],
                          emit_linenums=bool(os.environ.get("PANCOAT_PROFILE_BUILD")),
                          compiler_directives={"boundscheck": False, "wraparound": False,
                                               "cdivision": True, "initializedcheck": False}),
    zip_safe=False,
)
