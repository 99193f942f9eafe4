"""The dynamic angle of the peer drum, measured the same way for LIGGGHTS and pancoat.

    python benchmarks/peers/angles.py liggghts [--work build/peers] [--seconds 2.5]
    python benchmarks/peers/angles.py pancoat RUN.h5 [RUN.h5 ...]

``liggghts`` runs the deck (benchmarks/peers/liggghts/in.drum: 1500 spheres in the
240-triangle 60-gon, settled 0.3 s and turned 1.0 s at 5e-6 s) for ``--seconds`` more at
2e-6 s with a dump every 0.1 s, then reads the dumps.  Every frame, LIGGGHTS's or a
pancoat run file's, goes through pancoat's own free-surface fit
(pancoat.core.analysis.surface_frame: the central 60 % of the surface points, the
central slab of the width), so the two angles differ only by what the codes compute.
LIGGGHTS's frame (axis z, gravity -y, turning about +z) is taken into pancoat's
(axis y, gravity -z, turning about +y) by (x, y, z) -> (-x, z, y), a proper rotation.
Prints each frame's angle and the mean and standard deviation over the frames after
``--skip`` seconds of rotation.
"""
from __future__ import annotations

import argparse
import glob
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
R_DRUM, W_DRUM, D = 0.145, 0.105, 7.56e-3
DT, DT_PREP, SETTLE_STEPS, SPIN_STEPS = 2e-6, 5e-6, 60000, 200000


def read_dump(path):
    """(step, positions, velocities) of the last snapshot in a LIGGGHTS 'dump custom'."""
    with open(path) as f:
        text = f.read()
    last = [b for b in text.split("ITEM: TIMESTEP") if b.strip()][-1]
    step = int(last.split()[0])
    head, body = last.split("ITEM: ATOMS")
    lines = body.splitlines()
    cols = lines[0].split()
    data = np.array([ln.split() for ln in lines[1:] if ln.strip()], float)
    pick = lambda names: data[:, [cols.index(n) for n in names]]
    return step, pick(("x", "y", "z")), pick(("vx", "vy", "vz"))


def to_pancoat(p):
    """LIGGGHTS's frame to pancoat's: (x, y, z) -> (-x, z, y)."""
    return np.stack([-p[:, 0], p[:, 2], p[:, 1]], axis=1)


def angles_of(frames):
    from pancoat.core.analysis import surface_frame
    out = []
    for t, pos, vel in frames:
        s = surface_frame(pos, vel, R_DRUM, D, width=W_DRUM, omega=1.0)
        out.append((t, s.angle_deg if s.ok else float("nan")))
    return out


def liggghts_frames(work, seconds, run=True):
    lig = os.path.join(work, "liggghts")
    if run:
        every = int(round(0.1 / DT))
        steps = int(round(seconds / DT))
        subprocess.run(["liggghts", "-in", "in.drum", "-var", "BENCH_STEPS", str(steps), "-var", "DT", repr(DT),
                        "-var", "DT_PREP", repr(DT_PREP), "-var", "SETTLE_STEPS", str(SETTLE_STEPS),
                        "-var", "SPIN_STEPS", str(SPIN_STEPS), "-var", "DUMP_EVERY", str(every),
                        "-var", "DUMP", "../results/angle_*.dump", "-log", "../logs/angle.log",
                        "-screen", "../logs/angle.screen"],
                       cwd=lig, env=dict(os.environ, OMP_NUM_THREADS="1"), check=True)
    frames = []
    for path in glob.glob(os.path.join(work, "results", "angle_*.dump")):
        step, p, v = read_dump(path)
        # rotation time: the 1.0 s spin-up, then the timed steps after it
        t = SPIN_STEPS * DT_PREP + (step - SETTLE_STEPS - SPIN_STEPS) * DT
        frames.append((t, to_pancoat(p), to_pancoat(v)))
    return sorted(frames, key=lambda f: f[0])


def pancoat_frames(path):
    import h5py
    with h5py.File(path, "r") as f:
        t = f["frames/time"][:] - float(f.attrs.get("rotation_start", 0.0))
        for k in range(len(t)):
            if t[k] >= 0:
                yield float(t[k]), f["frames/position"][k], f["frames/velocity"][k]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("code", choices=("liggghts", "pancoat"))
    ap.add_argument("runs", nargs="*", help="pancoat run files")
    ap.add_argument("--work", default=os.path.join(os.path.dirname(os.path.dirname(HERE)), "build", "peers"))
    ap.add_argument("--seconds", type=float, default=2.5, help="liggghts: rotation after the 1 s spin-up [s]")
    ap.add_argument("--skip", type=float, default=2.0, help="average over frames after this rotation time [s]")
    ap.add_argument("--no-run", action="store_true", help="liggghts: only read the dumps already there")
    args = ap.parse_args(argv)
    if args.code == "liggghts":
        sys.path.insert(0, HERE)
        from run_peers import prepare_work
        prepare_work(args.work)
        frames = liggghts_frames(args.work, args.seconds, run=not args.no_run)
    else:
        frames = [fr for path in args.runs for fr in pancoat_frames(path)]
    rows = angles_of(frames)
    for t, a in rows:
        print(f"t_rot = {t:6.2f} s   angle = {a:6.2f} deg")
    keep = np.array([a for t, a in rows if t >= args.skip and np.isfinite(a)])
    if len(keep) == 0:
        print(f"{args.code}: no frame after {args.skip:g} s of rotation with a surface", file=sys.stderr)
        return 1
    print(f"{args.code}: dynamic angle {keep.mean():.2f} +- {keep.std(ddof=1) if len(keep) > 1 else 0:.2f} deg "
          f"(mean +- sd over {len(keep)} frames after {args.skip:g} s of rotation)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
