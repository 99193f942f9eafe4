"""Error against run time: one scene run at several time steps, each compared with a fine
reference run (``pancoat convergence``; the GUI can call :func:`study` the same way).

What is compared depends on the scene:

- collision scenes (explicit ``[[body]]``, no drum): at the end of the run, the moving
  bodies' velocity and spin, and the total energy.  Leapfrog stores v(t - dt/2); the
  comparison uses v(t) = v(t - dt/2) + g dt/2 (exact in free flight, checked: no body
  may be in contact at the end), so the half-step offset is not counted as error.
- drum scenes: the dynamic angle of repose (deg) and the surface-velocity profile along
  the chord (L2 over the chord bins both runs define, relative to the reference
  profile's L2 norm), via :func:`pancoat.core.analysis.analyze`, and the mean kinetic
  energy over the recorded frames.  A drum bed is chaotic: two runs agree only
  statistically, so these are the averaged outputs, and their scatter (the analysis's
  angle_std) sets a floor below which an "error" is noise.

Every error is also given relative (dimensionless) so that one log-log plot shows them
all: velocity against |v_ref|, spin against max(|w_ref|, |v_ref| / bounding radius)
(a flat drop has no spin to be relative to), energy against the reference's initial
total |E|, angle against the reference angle.

Each run's wall time is measured around the engine only (not the set-up or writing);
the machine may be shared, which the caller should say when quoting the figures.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .scene import Scene, load_scene
from .simulation import NumericalFailure, Simulation, choose_dt
from .stability import check_scene

COLLISION_METRICS = ("velocity", "spin", "energy")
DRUM_METRICS = ("angle", "profile", "energy")


class StudyCancelled(Exception):
    """Raised by :func:`study` when ``should_stop()`` turned true; ``results`` holds the
    runs that finished before (no errors: the reference had not run)."""

    def __init__(self, results):
        super().__init__("the study was cancelled")
        self.results = results


@dataclass(frozen=True)
class StudyProgress:
    """Where a study stands, handed to ``study(progress=...)`` after each chunk of a run.

    index, runs : int            this run (0-based) of how many (the reference is the last)
    label : str                  "2e-06", "auto" or "reference"
    dt : float [s]
    fraction : float             of this run's steps
    overall : float              of all the runs' steps (a step costs about the same at any dt)
    eta_seconds : float [s wall] nan until a step has run
    result : RunResult or None   the finished run, on the last call for it
    """

    index: int
    runs: int
    label: str
    dt: float
    fraction: float
    overall: float
    eta_seconds: float
    result: "RunResult | None" = None


def scene_kind(scene: Scene) -> str:
    """"drum" for a drum fill, "collision" for explicit bodies without a drum."""
    if scene.drum is not None and not scene.bodies:
        return "drum"
    if scene.bodies:
        return "collision"
    raise ValueError("the scene has neither [[body]] entries nor a [drum] fill: nothing to compare")


def metrics_for(kind: str) -> tuple:
    return COLLISION_METRICS if kind == "collision" else DRUM_METRICS


def _chosen_metrics(kind: str, metrics) -> tuple:
    """The metrics asked for (default: all of the scene kind's); refuses the others."""
    allowed = metrics_for(kind)
    metrics = tuple(metrics) if metrics else allowed
    bad = [m for m in metrics if m not in allowed]
    if bad:
        raise ValueError(f"--metric {','.join(bad)}: not a metric of a {kind} scene (allowed: {', '.join(allowed)})")
    return metrics


@dataclass
class RunResult:
    dt: float
    label: str                   # "1e-06", "auto", "reference"
    steps: int = 0
    wall_seconds: float = math.nan
    status: str = "ok"           # "ok" or the guard's message
    outputs: dict = field(default_factory=dict)
    errors: dict = field(default_factory=dict)          # absolute, in the outputs' units
    relative: dict = field(default_factory=dict)        # dimensionless


def _with_dt(scene_source, overrides, dt, kind) -> Scene:
    extra = (f"run.dt={dt!r}",)
    if kind == "collision":
        # a collision study writes no frames: let any dt up to the duration be tried
        base = load_scene(scene_source, overrides=overrides)
        extra += (f"run.output_interval={base.run.duration!r}",)
    return load_scene(scene_source, overrides=tuple(overrides) + extra)


def _collision_outputs(sim: Simulation) -> dict:
    st = sim.state
    moving = st["fixed"] == 0
    g = np.asarray(sim.scene.gravity, float)
    if int(np.sum(sim.counts())) > 0:
        raise ValueError("a body is still in contact at the end of the run: lengthen run.duration "
                         "so the comparison falls in free flight")
    v = st["velocity"][moving] + 0.5 * sim.dt * g     # v(t) from v(t - dt/2), free flight
    # (the engine's energy is taken at t - dt/2, where both the velocities and the
    # potential it evaluates sit; in free flight that is the energy at t)
    return dict(velocity=v.tolist(), spin=st["omega_world"][moving].tolist(), energy=float(sum(sim.energy())),
                bounding_radius=sim.scene.particles.geometry.bounding_radius)


def _run_collision(scene: Scene, label: str, on_progress=None) -> RunResult:
    sim = Simulation(scene)
    steps = int(round(scene.run.duration / sim.dt))
    res = RunResult(sim.dt, label, steps)
    res.outputs["energy_start"] = float(sum(sim.energy()))
    # engine time only: the progress callback (a GUI's signal) is left out of the sum
    engine, t0 = 0.0, time.perf_counter()
    try:
        done, chunk = 0, 4096
        while done < steps:
            k = min(chunk, steps - done)
            t0 = time.perf_counter()
            sim.run(k)
            engine += time.perf_counter() - t0
            done += k
            if on_progress is not None:
                on_progress(done / steps)
    except NumericalFailure as e:
        res.wall_seconds = engine + time.perf_counter() - t0
        res.status = f"guard: {e.what} at t = {e.time:.4g} s"
        return res
    res.wall_seconds = engine
    res.outputs.update(_collision_outputs(sim))
    return res


def _run_drum(scene: Scene, label: str, workdir: str, on_progress=None) -> RunResult:
    from dataclasses import replace

    from .analysis import analyze          # the drum analysis owns the angle and profile
    from .io import RunWriter
    from .runner import FAILED, INTERRUPTED, run_to_writer
    # the analysis reads positions and velocities only: write nothing else
    scene = replace(scene, output=replace(scene.output, fields=("position", "velocity")))
    sim = Simulation(scene)
    res = RunResult(sim.dt, label)
    path = os.path.join(workdir, f"run_{label}_{sim.dt:.3e}.h5")
    writer = RunWriter(path, sim, "convergence")
    report = None if on_progress is None else (lambda p: on_progress(p.fraction))
    t0 = time.perf_counter()
    run = run_to_writer(sim, writer, on_progress=report)
    t_engine = time.perf_counter() - t0
    if run.status == INTERRUPTED:       # Ctrl-C ends the whole study, not this run alone
        raise KeyboardInterrupt
    if run.status == FAILED:
        e = run.failure
        res.wall_seconds = t_engine
        res.status = f"guard: {e.what} at t = {e.time:.4g} s"
        res.steps = sim.step
        return res
    res.steps = sim.step
    res.wall_seconds = t_engine
    a = analyze(path)
    import h5py
    with h5py.File(path, "r") as f:
        ke = f["energy/kinetic"][()]
    res.outputs = dict(angle=a.angle_mean, angle_std=a.angle_std, x_bins=np.asarray(a.x_bins).tolist(),
                       profile=np.asarray(a.profile_mean).tolist(), energy=float(np.mean(ke)),
                       regime=a.regime, warnings=list(a.warnings))
    return res


def _collision_errors(r: RunResult, ref: RunResult) -> None:
    v, vr = np.asarray(r.outputs["velocity"]), np.asarray(ref.outputs["velocity"])
    w, wr = np.asarray(r.outputs["spin"]), np.asarray(ref.outputs["spin"])
    v_scale = float(np.linalg.norm(vr))
    w_scale = max(float(np.linalg.norm(wr)), v_scale / ref.outputs["bounding_radius"])
    e_scale = abs(ref.outputs["energy_start"]) or 1.0
    r.errors = dict(velocity=float(np.linalg.norm(v - vr)), spin=float(np.linalg.norm(w - wr)),
                    energy=abs(r.outputs["energy"] - ref.outputs["energy"]))
    r.relative = dict(velocity=r.errors["velocity"] / v_scale if v_scale else math.nan,
                      spin=r.errors["spin"] / w_scale if w_scale else math.nan,
                      energy=r.errors["energy"] / e_scale)


def _drum_errors(r: RunResult, ref: RunResult) -> None:
    p, pr = np.asarray(r.outputs["profile"], float), np.asarray(ref.outputs["profile"], float)
    both = np.isfinite(p) & np.isfinite(pr)
    l2 = float(np.sqrt(np.mean((p[both] - pr[both]) ** 2))) if both.any() else math.nan
    l2_ref = float(np.sqrt(np.mean(pr[both] ** 2))) if both.any() else math.nan
    r.errors = dict(angle=abs(r.outputs["angle"] - ref.outputs["angle"]), profile=l2,
                    energy=abs(r.outputs["energy"] - ref.outputs["energy"]))
    r.relative = dict(angle=r.errors["angle"] / abs(ref.outputs["angle"]) if ref.outputs["angle"] else math.nan,
                      profile=l2 / l2_ref if l2_ref else math.nan,
                      energy=r.errors["energy"] / ref.outputs["energy"] if ref.outputs["energy"] else math.nan)


@dataclass
class Study:
    scene: str
    kind: str
    metrics: tuple
    reference: RunResult
    rows: list
    wall_seconds: float

    def to_dict(self) -> dict:
        def clean(x):
            if isinstance(x, float) and not math.isfinite(x):
                return None
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            if isinstance(x, list):
                return [clean(v) for v in x]
            return x
        return clean(dict(scene=self.scene, kind=self.kind, metrics=list(self.metrics),
                          reference=asdict(self.reference), rows=[asdict(r) for r in self.rows],
                          wall_seconds=self.wall_seconds))

    def table(self) -> str:
        units = dict(velocity="m/s", spin="rad/s", energy="J", angle="deg", profile="m/s")
        ref = self.reference
        head = f"{'dt [s]':>12} {'steps':>9} {'wall [s]':>9}" + "".join(
            f" {m + ' err [' + units[m] + ']':>20} {'rel':>9}" for m in self.metrics) + "  status"
        lines = [f"{self.scene}: {self.kind} scene; reference dt = {ref.dt:.4g} s "
                 f"({ref.steps} steps, {ref.wall_seconds:.3g} s wall)"]
        if self.kind == "drum":
            o = ref.outputs
            lines.append(f"reference: angle {o['angle']:.2f} deg with a frame-to-frame sd of {o['angle_std']:.2f} "
                         f"deg ({o['regime']}); a drum bed is chaotic, so differences of the order of that "
                         f"scatter are noise, not dt error")
            lines += [f"reference analysis: {w}" for w in o.get("warnings", [])]
        lines.append(head)
        for r in self.rows:
            label = f"{r.dt:.4g}" + (" auto" if r.label == "auto" else "")
            line = f"{label:>12} {r.steps:>9d} {r.wall_seconds:9.3g}"
            for m in self.metrics:
                e, q = r.errors.get(m, math.nan), r.relative.get(m, math.nan)
                line += f" {e:20.3e} {q:9.2e}"
            lines.append(line + "  " + r.status)
        return "\n".join(lines)


def study(scene_source, dts, reference_dt=None, metrics=None, overrides=(), include_auto=True,
          log=None, workdir=None, progress=None, should_stop=None) -> Study:
    """Run the scene at each dt (and at dt = "auto" when ``include_auto``) and at the
    reference dt (default min(dts) / 4), and compare their key outputs.

    ``progress(StudyProgress)`` is called at the start of each run, after each of its
    chunks and when it ends (the GUI's tab shows it).  When ``should_stop()`` is true at
    one of those points the study ends there with :class:`StudyCancelled` (the run under
    way is abandoned, its temporary file removed)."""
    base = load_scene(scene_source, overrides=overrides)
    kind = scene_kind(base)
    metrics = _chosen_metrics(kind, metrics)
    dts = sorted(float(d) for d in dts)
    ref_dt = float(reference_dt) if reference_dt is not None else dts[0] / 4.0
    plan = [(dt, f"{dt:g}") for dt in dts]
    if include_auto:
        auto_scene = load_scene(scene_source, overrides=tuple(overrides) + ('run.dt="auto"',))
        plan.append((choose_dt(auto_scene).dt, "auto"))
    plan.sort(key=lambda p: -p[0])                 # coarse (cheap) first: the ETA settles early
    plan.append((ref_dt, "reference"))
    total_steps = sum(base.run.duration / dt for dt, _ in plan)
    t_start = time.perf_counter()
    tmp = tempfile.TemporaryDirectory(prefix="pancoat-conv-") if workdir is None and kind == "drum" else None
    wd = workdir or (tmp.name if tmp else None)
    results = []
    done_steps = 0.0

    def tick(k, dt, label, fraction, result=None):
        # between chunks only: the engine is not running, so stopping here is clean
        if progress is not None:
            run_steps = base.run.duration / dt
            overall = min(1.0, (done_steps + fraction * run_steps) / total_steps)
            elapsed = time.perf_counter() - t_start
            eta = elapsed / overall * (1.0 - overall) if overall > 0 else math.nan
            progress(StudyProgress(k, len(plan), label, dt, fraction, overall, eta, result))
        if result is None and should_stop is not None and should_stop():
            raise StudyCancelled(list(results))

    try:
        for k, (dt, label) in enumerate(plan):
            scene = auto_scene if label == "auto" else _with_dt(scene_source, overrides, dt, kind)
            if log is not None:
                elapsed = time.perf_counter() - t_start
                eta = elapsed / done_steps * (total_steps - done_steps) if done_steps else math.nan
                log(f"[{k + 1}/{len(plan)}] dt = {dt:.4g} s ({label}), "
                    f"{base.run.duration / dt:.0f} steps; ETA {eta:.0f} s" if eta == eta else
                    f"[{k + 1}/{len(plan)}] dt = {dt:.4g} s ({label}), {base.run.duration / dt:.0f} steps")
            chk = check_scene(scene)
            tick(k, dt, label, 0.0)

            def on_progress(fraction, k=k, dt=dt, label=label):
                tick(k, dt, label, fraction)
            r = (_run_collision(scene, label, on_progress) if kind == "collision"
                 else _run_drum(scene, label, wd, on_progress))
            if not chk.stable:
                r.status += f" (dt beyond the stability limit {chk.dt_limit:.3g} s, pancoat check)"
            results.append(r)
            tick(k, dt, label, 1.0, r)
            done_steps += base.run.duration / dt
    finally:
        if tmp is not None:
            tmp.cleanup()
    ref = results[-1]
    if not ref.status.startswith("ok"):
        raise NumericalFailure(f"the reference run failed ({ref.status})", "Lower --reference.", 0.0)
    rows = sorted(results[:-1], key=lambda r: r.dt)
    for r in rows:
        if r.status.startswith("ok"):
            (_collision_errors if kind == "collision" else _drum_errors)(r, ref)
    name = str(getattr(base, "source_path", None) or "scene")
    return Study(name, kind, metrics, ref, rows, time.perf_counter() - t_start)


# ----------------------------------------------------------------- shape fidelity
def parse_shapes(text: str) -> list:
    """"exact,10,26" -> ["exact", 10, 26]; raises ValueError naming the bad entry."""
    out = []
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        if part == "exact":
            out.append("exact")
            continue
        try:
            n = int(part)
        except ValueError:
            n = 0
        if n < 1 or str(n) != part:
            raise ValueError(f'--shapes {text}: "{part}" is neither "exact" nor a member count >= 1')
        out.append(n)
    if not out:
        raise ValueError(f"--shapes {text}: give at least one of exact, 10, 26, 66, 178")
    return out


def _shape_overrides(shape) -> tuple:
    if shape == "exact":
        return ('particles.shape="tablet"',)
    return ('particles.shape="multisphere"', f"particles.spheres={int(shape)}")


@dataclass
class ShapeStudy:
    """The scene's bodies as the exact tablet and as multi-sphere tablets, same dt; errors
    against the exact tablet (rows: RunResult with label = "exact" or the member count)."""
    scene: str
    kind: str
    metrics: tuple
    dt: float
    reference: RunResult
    rows: list
    wall_seconds: float

    def to_dict(self) -> dict:
        return Study.to_dict(self) | dict(dt=self.dt)

    def table(self) -> str:
        units = dict(velocity="m/s", spin="rad/s", energy="J", angle="deg", profile="m/s")
        ref = self.reference
        lines = [f"{self.scene}: {self.kind} scene at dt = {self.dt:.4g} s; reference: the exact tablet "
                 f"({ref.steps} steps, {ref.wall_seconds:.3g} s wall)"]
        if self.kind == "drum":
            o = ref.outputs
            lines.append(f"exact tablet: angle {o['angle']:.2f} deg, frame-to-frame sd {o['angle_std']:.2f} deg "
                         f"({o['regime']}); differences of the order of that scatter are noise")
        else:
            lines.append("exact tablet: " + ", ".join(f"{m} {ref.outputs[m]}" for m in ("velocity", "spin")
                                                      if m in ref.outputs))
        lines.append(f"{'shape':>12} {'steps':>9} {'wall [s]':>9} {'x exact':>8}" + "".join(
            f" {m + ' err [' + units[m] + ']':>20} {'rel':>9}" for m in self.metrics) + "  status")
        for r in [ref] + self.rows:
            label = "exact" if r is ref else f"{r.label} spheres"
            line = f"{label:>12} {r.steps:>9d} {r.wall_seconds:9.3g} {r.wall_seconds / ref.wall_seconds:8.2f}"
            for m in self.metrics:
                e, q = (0.0, 0.0) if r is ref else (r.errors.get(m, math.nan), r.relative.get(m, math.nan))
                line += f" {e:20.3e} {q:9.2e}"
            lines.append(line + "  " + r.status)
        return "\n".join(lines)


def shape_study(scene_source, shapes, metrics=None, overrides=(), log=None, workdir=None) -> ShapeStudy:
    """Run the scene's bodies as each shape of ``shapes`` ("exact" or a member count) at
    the scene's own dt (dt = "auto" is resolved once, for the exact tablet, and used for
    all), and compare each with the exact tablet.  The scene must give tablet dimensions
    (particles.shape = "tablet" or "multisphere")."""
    base = load_scene(scene_source, overrides=overrides)
    if not base.particles.tablet_like:
        raise ValueError(f'--shapes: particles.shape = "{base.particles.shape}": needs a tablet '
                         f'("tablet" or "multisphere") to represent')
    kind = scene_kind(base)
    metrics = _chosen_metrics(kind, metrics)
    exact = load_scene(scene_source, overrides=tuple(overrides) + _shape_overrides("exact"))
    dt = choose_dt(exact).dt
    plan = ["exact"] + [s for s in shapes if s != "exact"]
    t_start = time.perf_counter()
    tmp = tempfile.TemporaryDirectory(prefix="pancoat-shapes-") if workdir is None and kind == "drum" else None
    wd = workdir or (tmp.name if tmp else None)
    results = []
    try:
        for k, shape in enumerate(plan):
            if log is not None:
                log(f"[{k + 1}/{len(plan)}] {shape if shape == 'exact' else f'{shape} spheres'}, dt = {dt:.4g} s")
            scene = _with_dt(scene_source, tuple(overrides) + _shape_overrides(shape), dt, kind)
            label = str(shape)
            r = _run_collision(scene, label) if kind == "collision" else _run_drum(scene, label, wd)
            results.append(r)
    finally:
        if tmp is not None:
            tmp.cleanup()
    ref = results[0]
    if not ref.status.startswith("ok"):
        raise NumericalFailure(f"the exact-tablet run failed ({ref.status})", "Lower run.dt.", 0.0)
    rows = results[1:]
    for r in rows:
        if r.status.startswith("ok"):
            (_collision_errors if kind == "collision" else _drum_errors)(r, ref)
    name = str(getattr(base, "source_path", None) or "scene")
    return ShapeStudy(name, kind, metrics, dt, ref, rows, time.perf_counter() - t_start)
