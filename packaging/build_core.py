"""Build the compiled core in place, profile-guided where GCC can (``make``'s build step).

    python packaging/build_core.py            # what `make run` and `make test` call
    python packaging/build_core.py --plain    # setup.py build_ext --inplace, nothing more
    python packaging/build_core.py --train    # (internal) the training workload
    python packaging/build_core.py --variant noguard   # an engine variant, beside the product

A profile-guided build compiles the engine three ways in one go:

1. ``PANCOAT_PGO=generate``: an engine that counts how often each branch goes which way,
   into ``build/pgo/``;
2. the training workload (below, about 20 s with that slower engine): small drums of
   tablets and of spheres, packed and turning, so the counts are those of a flowing bed;
3. ``PANCOAT_PGO=use``: the engine compiled again with those counts, so GCC lays out the
   step for the way its branches usually go and inlines by what is hot.

The arithmetic is not touched (no fast-math, no FMA): the results are bit for bit those
of a plain build, which ``tests/core/test_build.py`` checks.  On this project's drum bench
the profile-guided engine ran tablets and spheres about 5 % faster (docs/performance.md).

The build is skipped when the engine in ``core/`` was made from the same sources, flags
and compiler (a key in ``build/pgo/key``), so ``make test`` after ``make run`` costs
nothing.  Without GCC, with ``PANCOAT_PGO=off``, or when any step fails, it falls back to
the plain build and says why; a failed training never leaves a half-built engine behind.
"""
from __future__ import annotations

import glob
import hashlib
import os
import shutil
import subprocess
import sys
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
PGO_DIR = os.path.join(ROOT, "build", "pgo")
KEY_FILE = os.path.join(PGO_DIR, "key")
#: the training's wall-time limit with the counting engine (it takes ~20 s)
TRAIN_TIMEOUT_S = 600


def _say(msg: str) -> None:
    print(f"pancoat build: {msg}", file=sys.stderr, flush=True)


def _setup(mode: str | None, *extra: str, only: str | None = None) -> None:
    env = dict(os.environ)
    env.pop("PANCOAT_PGO", None)
    env.pop("PANCOAT_ONLY", None)
    if mode:
        env["PANCOAT_PGO"] = mode
    if only:
        env["PANCOAT_ONLY"] = only
    subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace", *extra],
                   cwd=ROOT, env=env, check=True)


def _gcc_version() -> str | None:
    """The C compiler's version line when it is GCC >= 10 (-fprofile-partial-training),
    else None."""
    cc = os.environ.get("CC", "cc")
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
        macros = subprocess.run([cc, "-dM", "-E", "-x", "c", os.devnull], capture_output=True,
                                text=True).stdout
    except OSError:
        return None
    if "__clang__" in macros or "__GNUC__" not in macros:
        return None
    major = next((int(line.split()[2]) for line in macros.splitlines()
                  if line.startswith("#define __GNUC__ ")), 0)
    return out.splitlines()[0] if major >= 10 and out else None


def _key(compiler: str) -> str:
    h = hashlib.sha256()
    sources = sorted(glob.glob(os.path.join(ROOT, "core", "**", "*.pyx"), recursive=True)
                     + glob.glob(os.path.join(ROOT, "core", "**", "*.pxd"), recursive=True)
                     + glob.glob(os.path.join(ROOT, "core", "**", "*.pxi"), recursive=True)
                     + [os.path.join(ROOT, "setup.py"), os.path.abspath(__file__)])
    for path in sources:
        h.update(os.path.relpath(path, ROOT).encode())
        with open(path, "rb") as f:
            h.update(f.read())
    for var in ("PANCOAT_ARCH", "PANCOAT_NO_OPENMP", "PANCOAT_PROFILE_BUILD", "CC", "CFLAGS"):
        h.update(f"|{var}={os.environ.get(var, '')}".encode())
    import Cython
    import numpy
    h.update(f"|{compiler}|{sys.version}|Cython {Cython.__version__}|numpy {numpy.__version__}".encode())
    return h.hexdigest()


def _engine_so() -> str | None:
    found = glob.glob(os.path.join(ROOT, "core", "_engine.*.so"))
    return found[0] if found else None


def _stamp(key: str) -> str | None:
    """The key with the engine file's identity: a plain build of the same sources since
    (setup.py by hand) changes the file and so asks for the profile-guided build again."""
    so = _engine_so()
    if so is None or not all(glob.glob(os.path.join(ROOT, *part)) for part in
                             (("core", "contact", "_probe.*.so"), ("core", "_spray.*.so"))):
        return None
    st = os.stat(so)
    return f"{key}\n{st.st_size} {st.st_mtime_ns}\n"


def _read_stamp() -> str | None:
    try:
        with open(KEY_FILE) as f:
            return f.read()
    except OSError:
        return None


#: the wet training's coating liquid (wet_drop.toml's, Table 4.4)
WET = """
[liquid]
viscosity = 0.1
surface_tension = 0.021
bridge_volume_ratio = 1.1e-4
"""


def _up_to_date(key: str) -> bool:
    """The engine in core/ is the profile-guided build of these sources (no engine, no
    key, or another file there: not)."""
    stamp = _stamp(key)
    return stamp is not None and stamp == _read_stamp()


def _train() -> None:
    """The training workload: for each shape a 600-body drum packed at a coarse time step,
    then turning at the bench's step (the counts should be a flowing bed's, not a fill's
    free fall), and the tablets' heap once more with a coating liquid.  One thread: the
    counters are not atomic."""
    import numpy as np
    from pancoat.core import _engine
    if _engine.PGO != "generate" or not os.path.realpath(_engine.__file__).startswith(os.path.realpath(ROOT) + os.sep):
        sys.exit(f"the training imported {_engine.__file__} (PGO={_engine.PGO!r}), not the counting "
                 f"build in {ROOT}/core: is this tree installed in the running Python (make setup)?")
    from pancoat.bench import DT, drum_scene
    from pancoat.core.scene import load_scene
    from pancoat.core.simulation import Simulation
    for shape in ("tablet", "sphere"):
        t0 = time.perf_counter()
        text = drum_scene(shape, 600)
        coarse = text.replace(f"dt = {DT!r}", "dt = 1.5e-05")
        assert coarse != text, "drum_scene's dt line changed: update the training"
        fast = Simulation(load_scene(coarse))
        fast.engine.set_threads(1)
        omega = fast.engine.omega
        fast.engine.omega = 0.0
        fast.run(12000)                   # 0.18 s at rest: the heap
        fast.engine.omega = omega
        fast.run(4000)                    # 0.06 s turning
        sim = Simulation(load_scene(text))
        for k, v in sim.state.items():
            np.copyto(v, fast.state[k])
        sim.engine.drum_angle = fast.engine.drum_angle
        sim.engine.set_threads(1)
        sim.run(5000)                     # at the bench's step
        print(f"  trained on {shape}s: {int(sum(sim.counts()))} contacts, "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
        if shape == "tablet":
            # the same heap coated (the liquid stages: bridges, dashpots, wet walls)
            t0 = time.perf_counter()
            wet = Simulation(load_scene(text + WET))
            for k, v in wet.state.items():
                np.copyto(v, fast.state[k])
            wet.engine.drum_angle = fast.engine.drum_angle
            wet.engine.set_threads(1)
            wet.run(2000)
            print(f"  trained on wet tablets: {sum(wet.engine.bridge_count())} bridges, "
                  f"{time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)


def build() -> int:
    asked = os.environ.get("PANCOAT_PGO", "").strip()
    if asked not in ("", "off"):
        print(f"pancoat build: PANCOAT_PGO={asked!r}: make's build takes off (a plain build) or "
              f"nothing (profile-guided where the compiler allows)", file=sys.stderr)
        return 2
    compiler = None if asked == "off" else _gcc_version()
    if compiler is None:
        why = "PANCOAT_PGO=off" if asked == "off" else "the C compiler is not GCC >= 10"
        if os.path.exists(PGO_DIR):       # the engine there is profile-guided: replace it
            _say(f"{why}: plain build (replacing the profile-guided engine)")
            shutil.rmtree(PGO_DIR, ignore_errors=True)
            _setup(None, "--force")
        else:
            _setup(None)
        return 0
    key = _key(compiler)
    if _up_to_date(key):
        return 0                          # built profile-guided from these very sources
    t0 = time.perf_counter()
    _say("profile-guided build of the engine (counting build, ~20 s of training, final build)")
    shutil.rmtree(PGO_DIR, ignore_errors=True)
    os.makedirs(PGO_DIR)
    try:
        _setup("generate", "--force", only="_engine")
        env = dict(os.environ, OMP_NUM_THREADS="1")
        subprocess.run([sys.executable, os.path.abspath(__file__), "--train"], cwd=ROOT, env=env,
                       check=True, timeout=TRAIN_TIMEOUT_S)
        if not glob.glob(os.path.join(PGO_DIR, "**", "*.gcda"), recursive=True):
            raise RuntimeError("the training wrote no profile")
        _setup("use", "--force", only="_engine")
        _setup(None)                      # the other extensions (the engine is current)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, RuntimeError, OSError) as e:
        _say(f"profile-guided build failed ({e}); plain build instead")
        shutil.rmtree(PGO_DIR, ignore_errors=True)
        _setup(None, "--force")
        return 0
    except KeyboardInterrupt:
        # core/ may hold the counting build now: remove it rather than leave a slow engine
        # that writes profiles behind (the next make builds again)
        for so in glob.glob(os.path.join(ROOT, "core", "_engine.*.so")):
            os.remove(so)
        shutil.rmtree(PGO_DIR, ignore_errors=True)
        _say("interrupted: the engine is not built; run make again")
        return 130
    with open(KEY_FILE, "w") as f:
        f.write(_stamp(key))
    _say(f"engine built profile-guided in {time.perf_counter() - t0:.0f} s")
    return 0


def variant_arch(arch_flags: str) -> str:
    """setup.py's PANCOAT_ARCH that gives these ARCH_FLAGS (an installed engine's)."""
    march = [f.split("=", 1)[1] for f in arch_flags.split() if f.startswith("-march=")]
    return march[0] if march else "portable"


def build_variant(variant: str, log=sys.stderr, opt: str = "-O3") -> tuple[str, str]:
    """(path of the .so, module name) of the engine built with setup.py's
    PANCOAT_VARIANT=``variant`` (e.g. "noguard", "noliquid", "plain"), plain, for the
    installed engine's instruction set, so it differs from a plain build of the product
    by the options left out alone.  Built on first use (about a minute) under
    build/variants/<name>/<key>/ and kept there, keyed by the sources and flags; the
    source tree is never written.  ``opt``: the optimisation level (setup.py's
    PANCOAT_OPT); anything but -O3 is for checking behaviour, not for timing."""
    from pancoat.core import _engine
    names = sorted({v.strip() for v in variant.split(",") if v.strip()})
    if not names:
        raise ValueError("build_variant: no variant named")
    name = "_".join(names)
    module = f"pancoat.core._engine_{name}"
    env = {k: v for k, v in os.environ.items() if k not in ("PANCOAT_PGO", "PANCOAT_ONLY")}
    env.update(PANCOAT_VARIANT=",".join(names), PANCOAT_ARCH=variant_arch(_engine.ARCH_FLAGS), PANCOAT_OPT=opt)
    key = hashlib.sha256(f"{_key(_gcc_version() or '')}|{name}|{env['PANCOAT_ARCH']}|{opt}".encode()).hexdigest()[:12]
    out = os.path.join(ROOT, "build", "variants", name, key)
    found = glob.glob(os.path.join(out, "pancoat", "core", f"_engine_{name}.*.so"))
    if found:
        return found[0], module
    print(f"pancoat build: the {name} engine in {os.path.relpath(out, ROOT)} (once; about a minute)",
          file=log, flush=True)
    r = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--build-lib", out,
                        "--build-temp", os.path.join(out, "tmp")], cwd=ROOT, env=env,
                       capture_output=True, text=True)
    found = glob.glob(os.path.join(out, "pancoat", "core", f"_engine_{name}.*.so"))
    if r.returncode != 0 or not found:
        raise RuntimeError(f"building the {name} engine failed:\n{r.stderr[-3000:]}")
    return found[0], module


def load_engine_class(path: str, module: str):
    """The Engine class of the extension module at ``path`` (a variant build), loaded
    beside the installed engine."""
    import importlib.machinery
    import importlib.util
    loader = importlib.machinery.ExtensionFileLoader(module, path)
    spec = importlib.util.spec_from_file_location(module, path, loader=loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod.Engine


def main(argv: list[str]) -> int:
    if argv[1:] == ["--train"]:
        _train()
        return 0
    if argv[1:] == ["--plain"]:
        _setup(None)
        return 0
    if len(argv) == 3 and argv[1] == "--variant":
        print(build_variant(argv[2])[0])
        return 0
    if argv[1:]:
        print(__doc__, file=sys.stderr)
        return 2
    return build()


if __name__ == "__main__":
    sys.exit(main(sys.argv))
