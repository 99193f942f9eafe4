"""Engine variants built from text patches of core/_engine.pyx, and how to compare them.

`pancoat bench --guard` (app/bench_guard.py) and `pancoat bench --lean`
(app/bench_lean.py) each answer "what does this code cost?" by building, once, a copy
of the engine with exactly that code deleted, and running the same prepared bed with
both engines.  This module holds what the two share:

- `patched_source`: apply (what, old text, new text) patches; each old text must occur
  exactly once, so an edit of the engine makes the build fail loudly instead of
  silently measuring something else;
- `build_variant`: compile the patched source with the flags of setup.py, cached under
  build/<kind>/<hash of the patched source>/;
- `paired_times` / `timing_summary`: CPU time of the two engines in alternating rounds;
- `callgrind_counts`: instructions executed inside `Engine._advance` (callgrind,
  toggled on that one function), which do not depend on the machine's load;
- `prepared_bed`: the settled and turning drum bed, cached under build/bench-beds/ by
  the scene, the preparation and the engine build, because preparing it costs minutes.
"""
from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ENGINE_PYX = os.path.join(ROOT, "core", "_engine.pyx")

#: callgrind collects only inside this function (and what it calls: the OpenMP
#: regions, the kernels); the pattern must not match the ``._omp_fn.N`` children, or
#: entering one would toggle collection off again
ADVANCE_SYMBOL = "*Engine__advance"


class PatchError(RuntimeError):
    """A patch's text is not in core/_engine.pyx exactly once: the engine was edited."""


def engine_source() -> str:
    with open(ENGINE_PYX) as f:
        return f.read()


def patched_source(patches, parts=None, src: str | None = None, variant: str = "variant",
                   where: str = "the patches") -> str:
    """``src`` (default core/_engine.pyx) with ``patches`` applied: (what, old, new)
    triples, all of them or those whose ``what`` is in ``parts``.  Each ``old`` must occur
    exactly once, else PatchError names the patch."""
    src = engine_source() if src is None else src
    for what, old, new in patches:
        if parts is not None and what not in parts:
            continue
        count = src.count(old)
        if count != 1:
            raise PatchError(f"cannot build the {variant} engine: the {what} text is not in "
                             f"core/_engine.pyx as expected (found {count} times); update {where}")
        src = src.replace(old, new)
    return src


def _find_so(out: str, module: str) -> str | None:
    stem = module.rsplit(".", 1)[-1]
    for dirpath, _, files in os.walk(out):
        for f in files:
            if f.startswith(stem + ".") and f.endswith(".so"):
                return os.path.join(dirpath, f)
    return None


def build_variant(src: str, kind: str, module: str, log=sys.stderr, profile: bool = False) -> str:
    """Path of the extension compiled from ``src`` as ``module`` (its last part names the
    .pyx), built on first use (about a minute) under build/<kind>/<hash>/ with the
    compiler flags of setup.py, so it differs from the installed engine only by the
    patches.  ``profile``: also -g and #line directives (as PANCOAT_PROFILE_BUILD=1 in
    setup.py), so callgrind_annotate attributes instructions to .pyx lines."""
    # the installed core's instruction set (setup.py's PANCOAT_ARCH), so the variant
    # differs from it only by the patches
    from pancoat.core import _engine
    arch = _engine.ARCH_FLAGS.split()
    key = hashlib.sha256((src + ("|profile" if profile else "") + "|".join(arch)).encode()).hexdigest()[:12]
    out = os.path.join(ROOT, "build", kind, key)
    os.makedirs(out, exist_ok=True)
    found = _find_so(out, module)
    if found:
        return found
    stem = module.rsplit(".", 1)[-1]
    pyx = os.path.join(out, stem + ".pyx")
    with open(pyx, "w") as f:
        f.write(src)
    print(f"  building the {kind} engine variant in {out} (once; about a minute)", file=log)
    code = f"""
import numpy, sys
from Cython.Build import cythonize
from setuptools import Extension, setup
omp = ["-fopenmp"]
ext = Extension({module!r}, [{pyx!r}], include_dirs=[numpy.get_include()],
                extra_compile_args=["-O3", "-fno-math-errno", "-Wno-unused-function"] + {arch!r} + omp + {["-g"] if profile else []!r},
                extra_link_args=omp, define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")])
setup(name={kind!r}, ext_modules=cythonize([ext], language_level=3,
      include_path=[{os.path.join(ROOT, 'build', 'cython-include')!r}], quiet=True, emit_linenums={profile!r},
      compiler_directives={{"boundscheck": False, "wraparound": False, "cdivision": True,
                            "initializedcheck": False}}),
      script_args=["build_ext", "--build-lib", {out!r}, "--build-temp", {os.path.join(out, 'tmp')!r}])
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=out)
    if r.returncode != 0:
        raise RuntimeError(f"building the {kind} engine failed:\n" + r.stderr[-2000:])
    found = _find_so(out, module)
    if not found:
        raise RuntimeError(f"the {kind} engine was built but no .so is in {out}")
    return found


#: the module name of the plain build of the unpatched engine (see baseline_engine)
REFERENCE_MODULE = "pancoat.core._engine_reference"


def baseline_engine(log=sys.stderr):
    """(path, module) of the engine a variant is compared with: None for the installed
    one, unless that one was built profile-guided (make's build, setup.py PANCOAT_PGO=use).
    The variants are plain builds, so against a profile-guided engine they would be
    charged with the profile's layout too; the unpatched source built the variants' way
    differs from them by the patches alone."""
    from pancoat.core import _engine
    if _engine.PGO != "use":
        return None
    return build_variant(engine_source(), "reference", REFERENCE_MODULE, log=log), REFERENCE_MODULE


def load_engine_class(path: str, module: str):
    loader = importlib.machinery.ExtensionFileLoader(module, path)
    spec = importlib.util.spec_from_file_location(module, path, loader=loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod.Engine


# ---------------------------------------------------------------------- the bed
def twin(sim, engine_class=None, state=None):
    """A second simulation of ``sim``'s scene (or of the scene ``sim``) with ``engine_class`` (default the
    installed engine) on a copy of ``sim``'s current state, or of ``state`` (same
    particles, pose, speeds; the contact history restarts, which changes nothing in the
    workload), on one thread."""
    from pancoat.core import simulation as simmod
    state = state if state is not None else dict(
        {k: np.array(v, copy=True) for k, v in sim.state.items()},
        _omega=sim.engine.omega, _step=sim.engine.step)
    orig = simmod.Engine
    if engine_class is not None:
        simmod.Engine = engine_class
    try:
        t = simmod.Simulation(sim.scene if hasattr(sim, "scene") else sim)
    finally:
        simmod.Engine = orig
    for k, v in state.items():
        if not k.startswith("_"):
            t.state[k][...] = v
    t.engine.omega = float(state["_omega"])
    t.engine.step = int(state["_step"])
    t.engine.set_threads(1)
    return t


def _engine_so_hash() -> str:
    from pancoat.core import _engine
    with open(_engine.__file__, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:12]


def prepared_bed(shape: str, count: int, settle: float, spin: float, log=sys.stderr):
    """The bench's drum bed after ``settle`` s at rest and ``spin`` s turning
    (app/bench.py prepare), from build/bench-beds/ when this engine build prepared it
    before.  Returns (simulation, state dict with _omega and _step)."""
    from pancoat import bench
    from pancoat.core.scene import load_scene
    text = bench.drum_scene(shape, count)
    key = hashlib.sha256(f"{text}|{settle!r}|{spin!r}|{_engine_so_hash()}".encode()).hexdigest()[:12]
    path = os.path.join(ROOT, "build", "bench-beds", f"{shape}-{count}-{key}.npz")
    if os.path.exists(path):
        with np.load(path) as z:
            state = {k: z[k] for k in z.files}
        sim = twin(load_scene(text), None, state)
        print(f"  {shape}s: prepared bed from {os.path.relpath(path, ROOT)}", file=log)
        return sim, state
    sim = bench.prepare(shape, count, settle, spin, log=log)
    sim.engine.set_threads(1)
    state = dict({k: np.array(v, copy=True) for k, v in sim.state.items()},
                 _omega=np.float64(sim.engine.omega), _step=np.int64(sim.engine.step))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez(path + ".tmp.npz", **state)
    os.replace(path + ".tmp.npz", path)
    return sim, state


# ---------------------------------------------------------------------- wall (CPU) time
def paired_times(run_a, run_b, rounds: int):
    """CPU seconds of ``run_a()`` and ``run_b()`` in ``rounds`` rounds, back to back,
    the order alternating so a drift in the machine's load favours neither.  CPU time
    of this process, not wall time: on a shared machine the wall clock also counts the
    time other programs held the core."""
    def timed(f):
        t0 = time.process_time()
        f()
        return time.process_time() - t0
    run_a()                                  # warm up: first neighbour list, caches
    run_b()
    ta, tb = [], []
    for r in range(rounds):
        if r % 2:
            tb.append(timed(run_b))
        ta.append(timed(run_a))
        if not r % 2:
            tb.append(timed(run_b))
    return ta, tb


def timing_summary(ta, tb) -> dict:
    """The share a costs over b, two ways: the median and quartiles of the paired ratios
    (adjacent in time, so slow load changes cancel), and the ratio of the minima (each
    engine's least disturbed round)."""
    ta, tb = np.asarray(ta, float), np.asarray(tb, float)
    q1, med, q3 = np.percentile(ta / tb, [25, 50, 75])
    return dict(a_min=float(ta.min()), a_median=float(np.median(ta)),
                b_min=float(tb.min()), b_median=float(np.median(tb)),
                share_paired_median=float(med - 1.0), share_paired_quartiles=[float(q1 - 1.0), float(q3 - 1.0)],
                share_of_minima=float(ta.min() / tb.min() - 1.0))


# ---------------------------------------------------------------------- instruction counts
def callgrind_available() -> bool:
    return shutil.which("valgrind") is not None


def callgrind_counts(sim_state, scene_text: str, steps: int, engines: dict, log=sys.stderr,
                     parallel: int = 1, keep_dir: str | None = None, extra_args=()) -> dict:
    """Instructions executed inside Engine._advance over ``steps`` steps from the
    prepared bed ``sim_state``, for each engine in ``engines`` (label -> (path of the
    .so, module name), or None for the installed engine), each in its own process under
    ``valgrind --tool=callgrind --collect-atstart=no --toggle-collect=*Engine__advance``.
    Instruction counts do not depend on the machine's load; one run per engine is the
    whole measurement.  Returns label -> dict(instructions, particle_steps, per_particle_step,
    checksum of the final positions, status).  ``keep_dir``: copy the callgrind output
    files there (<label>.callgrind, for callgrind_annotate).  ``extra_args``: more
    valgrind options (e.g. --cache-sim=yes --branch-sim=yes)."""
    tmp = tempfile.mkdtemp(prefix="pancoat-callgrind-")
    try:
        np.savez(os.path.join(tmp, "state.npz"), **sim_state)
        with open(os.path.join(tmp, "scene.toml"), "w") as f:
            f.write(scene_text)
        procs = {}
        for idx, (label, eng) in enumerate(engines.items()):
            spec = dict(state=os.path.join(tmp, "state.npz"), scene=os.path.join(tmp, "scene.toml"),
                        steps=steps, engine=list(eng) if eng else None)
            sp = os.path.join(tmp, f"engine{idx}.json")      # labels may hold any character
            with open(sp, "w") as f:
                json.dump(spec, f)
            out = os.path.join(tmp, f"engine{idx}.callgrind")
            cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--collect-atstart=no",
                   f"--toggle-collect={ADVANCE_SYMBOL}", "--dump-instr=no", *extra_args,
                   sys.executable, "-m", "pancoat.bench_variants", "callgrind-child", sp]
            procs[label] = (cmd, out)
        results = {}
        labels = list(procs)
        print(f"  callgrind: {steps} steps with each of {', '.join(labels)} "
              f"(about 50x slower than native)", file=log)
        for i in range(0, len(labels), max(1, parallel)):
            batch = labels[i:i + max(1, parallel)]
            running = {lb: subprocess.Popen(procs[lb][0], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                            text=True) for lb in batch}
            for lb, p in running.items():
                so, se = p.communicate()
                if p.returncode != 0:
                    raise RuntimeError(f"callgrind run of {lb} failed:\n{se[-2000:]}")
                info = json.loads(so.strip().splitlines()[-1])
                ir = read_callgrind_total(procs[lb][1])
                info.update(instructions=ir, per_particle_step=ir / max(1, info["particle_steps"]))
                results[lb] = info
                if keep_dir:
                    os.makedirs(keep_dir, exist_ok=True)
                    safe = re.sub(r"[^\w.-]+", "_", lb)
                    shutil.copy(procs[lb][1], os.path.join(keep_dir, f"{safe}.callgrind"))
        return results
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def read_callgrind_total(path: str) -> int:
    """Total Ir of a callgrind output file (its ``summary:`` or ``totals:`` line)."""
    with open(path) as f:
        text = f.read()
    m = re.search(r"^(?:summary|totals):\s+(\d+)", text, re.M)
    if not m:
        raise RuntimeError(f"no summary line in {path}")
    return int(m.group(1))


def _callgrind_child(spec_path: str) -> int:
    """Runs inside valgrind: build the bed, advance, print what was done as JSON."""
    with open(spec_path) as f:
        spec = json.load(f)
    from pancoat.core.scene import load_scene
    with open(spec["scene"]) as f:
        scene = load_scene(f.read())
    with np.load(spec["state"]) as z:
        state = {k: z[k] for k in z.files}
    cls = load_engine_class(*spec["engine"]) if spec["engine"] else None
    sim = twin(scene, cls, state)
    r0 = sim.engine.rebuilds
    status, done = sim.engine.advance(int(spec["steps"]))
    pos = np.ascontiguousarray(sim.state["position"])
    print(json.dumps(dict(status=int(status), steps=int(done), particle_steps=int(done) * sim.n,
                          rebuilds=int(sim.engine.rebuilds - r0),
                          checksum=hashlib.sha256(pos.tobytes()).hexdigest()[:16])))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "callgrind-child":
        raise SystemExit(_callgrind_child(sys.argv[2]))
    raise SystemExit("usage: python -m pancoat.bench_variants callgrind-child SPEC.json")
