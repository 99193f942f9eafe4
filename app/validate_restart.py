"""``pancoat validate restart``: a settled bed started again from its saved state.

The scene's bed settles with the drum still (``--settle`` seconds, no rotation), with
Cundall damping (``--damping``, drum.settle_damping: without it a few tablets keep
rocking on their convex faces at the free surface, as nothing in the contact laws damps
rolling), then TAIL s without it, into a run file with its checkpoint.  Two new scenes
then start from that file with the drum still (speed_rpm = 0) and run 0.1 s: one from
the checkpoint, with the contact history (what ``[start] frame = -1`` takes), and one from
the last frame alone (a copy of the run file without its checkpoint).  Every step
records each body's speed and its distance from where it lay.  The start from the
checkpoint continues the bed bit for bit, so its figures are the bed's own residual
motion; the start from the frame is also compared with it, body by body: how far it
departs from the bed's own motion is the restart's jump.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np

#: the acceptance bounds the figures are set against: speed [m/s], share of the size
SPEED_BOUND = 0.02
MOVE_BOUND = 0.01
#: the bed settles with Cundall damping (without it, tablets rocking on their convex faces
#: at the free surface keep rocking: nothing in the contact laws damps rolling) ...
SETTLE_DAMPING = 0.3
#: how long [s] the bed settles by default (the 1500-tablet bed is at rest after 3 s)
SETTLE = 3.0
#: ... and then this long [s] without it, at the end of which it is saved
TAIL = 0.01


def settle_bed(scene, path, settle: float, damping: float = SETTLE_DAMPING) -> dict:
    """Settle ``scene``'s bed with the drum still for ``settle`` s, with Cundall damping
    ``damping`` (drum.settle_damping), then TAIL s more without it, into run file ``path``
    (its checkpoint beside it, at the last frame); the settled state's figures."""
    from pancoat.core.runner import run_to_file
    from pancoat.core.scene import SCHEMA, dump_toml, load_scene
    from pancoat.core.simulation import Simulation
    doc = SCHEMA.emit(scene)
    doc["drum"].update(speed_rpm=0.0, settle_time=float(settle), settle_damping=float(damping))
    doc["run"].update(duration=TAIL, output_interval=TAIL, checkpoint_interval=0.0)
    sim = Simulation(load_scene(dump_toml(doc)))
    t0 = time.perf_counter()
    res = run_to_file(sim, path, "validate-restart")
    if not res.ok:
        raise RuntimeError(f"the bed did not settle: {res.status} {res.message}")
    v = np.linalg.norm(sim.state["velocity"], axis=1)
    return dict(time=sim.time, damping=float(damping), bodies=sim.n, max_speed=float(v.max()), mean_speed=float(v.mean()),
                contacts=int(sim.counts().sum()), wall_seconds=time.perf_counter() - t0, dt=sim.dt,
                size=sim.body.guard_size)


def watch_restart(scene, source, watch: float, samples: int = 100) -> dict:
    """Start ``scene``'s bodies from run file ``source`` (its [start]) with the drum still
    and run ``watch`` s: each body's largest speed and distance from its start, and its
    positions at ``samples`` times (for the comparison of two restarts)."""
    from pancoat.core.scene import SCHEMA, dump_toml, load_scene
    from pancoat.core.simulation import Simulation
    doc = SCHEMA.emit(scene)
    doc["drum"].update(speed_rpm=0.0, settle_time="auto")
    doc["drum"].pop("fill_fraction", None)
    doc["particles"].pop("count", None)
    doc["run"].update(duration=float(watch), output_interval=float(watch))
    doc["start"] = {"from": os.fspath(source)}
    s = load_scene(dump_toml(doc))
    sim = Simulation(s)
    x0 = sim.state["position"].copy()
    steps = int(round(watch / sim.dt))
    every = max(1, steps // samples)
    vmax, dmax, track = np.zeros(sim.n), np.zeros(sim.n), []
    t0 = time.perf_counter()
    for k in range(steps):
        sim.run(1)
        vmax = np.maximum(vmax, np.linalg.norm(sim.state["velocity"], axis=1))
        dmax = np.maximum(dmax, np.linalg.norm(sim.state["position"] - x0, axis=1))
        if (k + 1) % every == 0:
            track.append(sim.state["position"].copy())
    return dict(checkpoint=s.start.checkpoint, vmax=vmax, dmax=dmax, track=np.array(track),
                wall_seconds=time.perf_counter() - t0)


def restart_figures(scene, settle: float = SETTLE, watch: float = 0.1, workdir=None,
                    damping: float = SETTLE_DAMPING) -> dict:
    """Settle ``scene``'s bed, start it again from its checkpoint and from its last frame,
    and compare (see the module docstring).  Figures in SI units."""
    own = workdir is None
    workdir = tempfile.mkdtemp(prefix="pancoat-restart-") if own else os.fspath(workdir)
    try:
        bed = os.path.join(workdir, "bed.h5")
        settled = settle_bed(scene, bed, settle, damping)
        frame_only = os.path.join(workdir, "bed_frame.h5")     # the same file without a checkpoint
        shutil.copyfile(bed, frame_only)
        runs = {"checkpoint": watch_restart(scene, bed, watch), "frame": watch_restart(scene, frame_only, watch)}
    finally:
        if own:
            shutil.rmtree(workdir, ignore_errors=True)
    size = settled["size"]
    ref = runs["checkpoint"]["track"]
    rows = []
    for name, r in runs.items():
        dev = np.linalg.norm(r["track"] - ref, axis=2).max(axis=0)
        rows.append(dict(start=name, used_checkpoint=bool(r["checkpoint"]), max_speed=float(r["vmax"].max()),
                         over_speed=int(np.sum(r["vmax"] > SPEED_BOUND)), max_move=float(r["dmax"].max()),
                         over_move=int(np.sum(r["dmax"] > MOVE_BOUND * size)),
                         max_departure=float(dev.max()), over_departure=int(np.sum(dev > MOVE_BOUND * size)),
                         wall_seconds=r["wall_seconds"]))
    return dict(settled=settled, watch=watch, size=size, speed_bound=SPEED_BOUND, move_bound=MOVE_BOUND * size,
                rows=rows)


def main_restart(args) -> int:
    from pancoat.core.scene import load_scene
    from pancoat.resources import SCENES
    scene = load_scene(args.scene or SCENES / "drum_tablets_1500.toml", overrides=args.set or ())
    res = restart_figures(scene, settle=SETTLE if args.settle is None else args.settle, watch=0.1,
                          damping=SETTLE_DAMPING if args.damping is None else args.damping)
    if getattr(args, "json", False):
        json.dump(res, sys.stdout, indent=1)
        print()
        return 0
    s, size = res["settled"], res["size"]
    print(f"{s['bodies']} {scene.particles.shape}s settled {s['time']:.3g} s with the drum still, Cundall "
          f"damping {s['damping']:g} but for the last {TAIL:g} s "
          f"(dt = {s['dt']:.3g} s, {s['wall_seconds']:.0f} s wall): largest speed {s['max_speed']:.3g} m/s, "
          f"mean {s['mean_speed']:.2g} m/s, {s['contacts']} contacts")
    print(f"then {res['watch']:g} s with the drum still, started from the saved state; bounds "
          f"{SPEED_BOUND:g} m/s and {MOVE_BOUND:.0%} of the size {size * 1e3:.3g} mm = {res['move_bound'] * 1e6:.0f} um")
    print(f"  {'start from':<22} {'max speed m/s':>13} {'> bound':>7} {'max move um':>11} {'> bound':>7} "
          f"{'departs from the bed um':>24} {'> bound':>7}")
    for r in res["rows"]:
        label = "checkpoint (history)" if r["start"] == "checkpoint" else "last frame (no history)"
        print(f"  {label:<22} {r['max_speed']:13.3g} {r['over_speed']:7d} {r['max_move'] * 1e6:11.3g} "
              f"{r['over_move']:7d} {r['max_departure'] * 1e6:24.3g} {r['over_departure']:7d}")
    print("  (the start from the checkpoint is the bed's own motion, bit for bit: 'departs' is each body's "
          "largest distance from it)")
    return 0
