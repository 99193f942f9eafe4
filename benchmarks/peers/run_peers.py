"""Time pancoat, LIGGGHTS and Yade on the same drum, one code at a time, on this machine.

    .venv/bin/python benchmarks/peers/run_peers.py [CASE ...] [--repeats N] [--work DIR]

CASE (default: pancoat-spheres-1 liggghts-spheres-1 yade-spheres-1):
  pancoat-spheres-T  pancoat-tablets-T   pancoat on T threads (the exact tablets: pancoat only)
  pancoat-spheresmesh-T                  pancoat's spheres in the peers' 240-triangle drum mesh
  liggghts-spheres-R                     LIGGGHTS on R MPI ranks (R > 1 through mpirun)
  yade-spheres-T                         Yade on T OpenMP threads (-jT)

The drum of ``pancoat bench``: 1500 spheres of 7.56 mm (rho 1200, E 1.28e9, nu 0.33,
friction 0.4, restitution 0.707) in a 29 cm x 10.5 cm drum with closed ends at 6 rpm.
Every code is prepared the same way, untimed: 0.3 s settling with the drum at rest and
1.0 s turning, at dt = 5e-6 s; then the timed phase, the turning drum at dt = 2e-6 s:
only these steps are timed (LIGGGHTS: its own "Loop time" of the last run; Yade:
perf_counter around O.run; pancoat: perf_counter around Simulation.run, as pancoat bench
times it).  particle-steps/s = particles x steps / wall seconds.

The decks (liggghts/in.drum, yade/drum.py) and their inputs (gen_geometry.py; the
tablet clumps of yade/drum.py: tablet_msm.py) are copied into the work folder (default
build/peers/ of the repository) and run there; each run appends one JSON line to
results/peers.jsonl there, and the table of all runs in that file (best and median per
case) is printed at the end.  Cases alternate within each repeat, never two at once: on
a shared machine compare the codes only within one such session.

LIGGGHTS and Yade are the Debian packages (``apt-get install liggghts yade``; see
README.md here).  The Yade state is prepared once per work folder (about 6 minutes).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
#: the timed phase's step and the preparation's (the decks' defaults)
DT, DT_PREP = 2e-6, 5e-6
SETTLE, SPIN = 0.3, 1.0
STEPS = {"pancoat": 20000, "liggghts": 50000, "yade": 20000}
DEFAULT_CASES = ("pancoat-spheres-1", "liggghts-spheres-1", "yade-spheres-1")


def parse_case(case: str) -> tuple[str, str, int]:
    """("pancoat" | "liggghts" | "yade", "spheres" | "tablets", threads or ranks)."""
    m = re.fullmatch(r"(pancoat|liggghts|yade)-(spheres|tablets|spheresmesh)-(\d+)", case)
    if not m or int(m.group(3)) < 1 or (m.group(2) != "spheres" and m.group(1) != "pancoat"):
        raise ValueError(f"{case!r}: not a case (pancoat-spheres-T, pancoat-spheresmesh-T, "
                         f"pancoat-tablets-T, liggghts-spheres-R, yade-spheres-T)")
    return m.group(1), m.group(2), int(m.group(3))


def prepare_work(work: str) -> None:
    """The decks and their inputs in ``work`` (data/ made once)."""
    for sub, files in (("", ("gen_geometry.py", "tablet_msm.py")), ("liggghts", ("in.drum",)),
                       ("yade", ("drum.py",))):
        os.makedirs(os.path.join(work, sub), exist_ok=True)
        for f in files:
            shutil.copy(os.path.join(HERE, sub, f), os.path.join(work, sub, f))
    os.makedirs(os.path.join(work, "results"), exist_ok=True)
    os.makedirs(os.path.join(work, "logs"), exist_ok=True)
    if not os.path.exists(os.path.join(work, "data", "spheres.data")):
        subprocess.run([sys.executable, "gen_geometry.py"], cwd=work, check=True)


def run_pancoat(shape: str, threads: int, steps: int, prep_threads: int | None = None) -> dict:
    """pancoat bench's bed, prepared at DT_PREP (on ``prep_threads``, default every
    core), then ``steps`` timed steps at DT."""
    import numpy as np
    from pancoat import bench
    from pancoat.core import _engine
    from pancoat.core.scene import load_scene
    from pancoat.core.simulation import Simulation
    kind = "tablet" if shape == "tablets" else "sphere"
    walls = "mesh" if shape == "spheresmesh" else "analytic"     # the peers' 60-gon, or the exact drum
    prepared = bench.prepare(kind, 1500, SETTLE, SPIN, threads=prep_threads, walls=walls)  # at bench.DT
    assert bench.DT == DT_PREP, "pancoat bench's step changed: update DT_PREP"
    text = bench.drum_scene(kind, 1500, walls)
    timed_text = text.replace(f"dt = {bench.DT!r}", f"dt = {DT!r}")
    assert timed_text != text, "drum_scene's dt line changed"
    sim = Simulation(load_scene(timed_text))
    for k, v in sim.state.items():
        np.copyto(v, prepared.state[k])
    sim.engine.drum_angle = prepared.engine.drum_angle
    r = bench.time_steps(sim, steps, threads)
    return dict(code=f"pancoat ({_engine.INSTRUCTION_SET}{', profile-guided' if _engine.PGO == 'use' else ''})",
                variant=shape, threads=threads, particles=sim.n, dt=DT, steps=steps,
                wall_s=r["wall_seconds"], particle_steps_per_s=r["particle_steps_per_second"],
                contacts_end=int(sum(r["contacts"])))


def run_liggghts(work: str, ranks: int, steps: int, tag: str) -> dict:
    log = os.path.join("..", "logs", f"liggghts_np{ranks}_{tag}.log")
    # (-screen none crashes LIGGGHTS 3.8.0's STL reader: the screen goes to a file)
    cmd = ["liggghts", "-in", "in.drum", "-var", "BENCH_STEPS", str(steps), "-var", "DT", repr(DT),
           "-var", "DT_PREP", repr(DT_PREP), "-var", "SETTLE_STEPS", str(round(SETTLE / DT_PREP)),
           "-var", "SPIN_STEPS", str(round(SPIN / DT_PREP)), "-log", log, "-screen", log[:-4] + ".screen"]
    if ranks > 1:
        cmd = ["mpirun", "--allow-run-as-root", "-np", str(ranks)] + cmd
    subprocess.run(cmd, cwd=os.path.join(work, "liggghts"), env=dict(os.environ, OMP_NUM_THREADS="1"),
                   check=True)
    with open(os.path.join(work, "liggghts", log)) as f:
        text = f.read()
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", text)
    wall, procs, nsteps, natoms = loops[-1]
    return dict(code="LIGGGHTS " + liggghts_version(text), variant="spheres", threads=int(procs),
                particles=int(natoms), dt=DT, steps=int(nsteps), wall_s=float(wall),
                particle_steps_per_s=int(natoms) * int(nsteps) / float(wall))


def liggghts_version(log_text: str) -> str:
    m = re.search(r"LIGGGHTS-PUBLIC ([\d.]+)", log_text)
    return m.group(1) if m else "(version not in the log)"


def run_yade(work: str, threads: int, steps: int, tag: str) -> dict:
    cwd = os.path.join(work, "yade")
    base = dict(os.environ, SHAPE="spheres", DT=repr(DT), DT_PREP=repr(DT_PREP), SETTLE_T=repr(SETTLE),
                SPIN_T=repr(SPIN))
    if not os.path.exists(os.path.join(cwd, "state", "spheres.yade.gz")):
        print("  yade: preparing the settled and turning bed once (untimed, about 6 minutes)", flush=True)
        with open(os.path.join(work, "logs", "yade_prep.log"), "w") as f:
            subprocess.run(["yade", "-x", "-n", "-j1", "drum.py"], cwd=cwd, env=dict(base, MODE="prep",
                           OMP_NUM_THREADS="1"), stdout=f, stderr=subprocess.STDOUT, check=True)
    logf = os.path.join(work, "logs", f"yade_spheres_j{threads}_{tag}.log")
    with open(logf, "w") as f:
        subprocess.run(["yade", "-x", "-n", f"-j{threads}", "drum.py"], cwd=cwd,
                       env=dict(base, MODE="bench", BENCH_STEPS=str(steps), OMP_NUM_THREADS=str(threads)),
                       stdout=f, stderr=subprocess.STDOUT, check=True)
    with open(logf) as f:
        r = json.loads([line for line in f if line.startswith("BENCH ")][-1][6:])
    return dict(code="Yade " + yade_version(), variant="spheres", threads=int(r["threads"]),
                particles=int(r["particles"]), dt=float(r["dt"]), steps=int(r["steps"]),
                wall_s=float(r["wall_s"]), particle_steps_per_s=float(r["particle_steps_per_s"]),
                contacts_end=int(r["real_contacts_end"]))


def yade_version() -> str:
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "yade"], capture_output=True,
                             text=True).stdout.strip()
    except OSError:
        out = ""
    return out or "(version unknown)"


def table(rows: list[dict]) -> str:
    """Markdown table, one line per (code, variant, threads, steps): runs, wall s min /
    median, particle-steps/s best / median."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["code"], r["variant"], r["threads"], r["dt"], r["steps"]), []).append(r)
    out = ["| code | bodies | dt [s] | steps timed | threads / ranks | runs | wall s min / median "
           "| particle-steps/s best / median |", "|---|---|---|---|---|---|---|---|"]
    for (code, variant, threads, dt, steps), g in groups.items():
        w = sorted(r["wall_s"] for r in g)
        n = g[0]["particles"]
        out.append(f"| {code} | {n} {variant} | {dt:g} | {steps} | {threads} | {len(g)} | "
                   f"{w[0]:.2f} / {statistics.median(w):.2f} | "
                   f"{n * steps / w[0]:.3g} / {n * steps / statistics.median(w):.3g} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", nargs="*", default=list(DEFAULT_CASES))
    ap.add_argument("--repeats", type=int, default=2, help="runs of each case, the cases alternating")
    ap.add_argument("--steps", type=int, help="timed steps of every case (default: pancoat and Yade "
                    f"{STEPS['pancoat']}, LIGGGHTS {STEPS['liggghts']})")
    ap.add_argument("--work", default=os.path.join(ROOT, "build", "peers"), help="work folder")
    ap.add_argument("--prep-threads", type=int, help="threads of pancoat's untimed preparation (default: "
                    "every core; 1 on a machine other work keeps busy)")
    args = ap.parse_args(argv)
    try:
        cases = [(c, *parse_case(c)) for c in args.cases]
    except ValueError as e:
        ap.error(str(e))
    missing = sorted({code for _, code, _, _ in cases if code != "pancoat" and shutil.which(code) is None})
    if missing:
        print(f"run_peers: {', '.join(missing)} not installed (apt-get install {' '.join(missing)})",
              file=sys.stderr)
        return 2
    prepare_work(args.work)
    raw = os.path.join(args.work, "results", "peers.jsonl")
    for rep in range(args.repeats):
        for case, code, shape, threads in cases:
            tag = time.strftime("%Y%m%d-%H%M%S")
            steps = args.steps or STEPS[code]
            load = os.getloadavg()[0]
            if code == "pancoat":
                r = run_pancoat(shape, threads, steps, args.prep_threads)
            elif code == "liggghts":
                r = run_liggghts(args.work, threads, steps, tag)
            else:
                r = run_yade(args.work, threads, steps, tag)
            r.update(case=case, repeat=rep, loadavg_before=load, when=time.strftime("%Y-%m-%d %H:%M:%S"))
            with open(raw, "a") as f:
                f.write(json.dumps(r) + "\n")
            print(f"{case:<20} run {rep + 1}: {r['wall_s']:8.2f} s wall, {r['particle_steps_per_s']:.3e} "
                  f"particle-steps/s (load before {load:.2f})", flush=True)
    with open(raw) as f:
        print("\n" + table([json.loads(line) for line in f if line.strip()]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
