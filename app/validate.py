"""``pancoat validate collisions``: Table 4.3 of the dissertation, side by side.

A tablet falls onto an identical tablet fixed horizontally (Table 4.1 conditions); the
offset X between the two centre lines is 0, R1/4, R1/2, 3R1/4, R1.  Case A: same
orientation; case B: the moving tablet tilted 11.25 deg about the x axis.  Reported:
the moving tablet's angular velocity about x after the rebound (rad/s; negative =
clockwise about +x), for both K0 settings, beside the dissertation's 3-sphere column.

Reading of Fig. 4.19 used here (the text leaves it open): the offset is along y, so
that the rebound spins the tablet about the x axis, the tilt axis of case B; the tablet
falls 10 cm before it first touches (it starts just above contact with the speed of a
10 cm drop: a first pass finds the contact height, the second pass corrects the speed).
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from pancoat.core.scene import load_scene
from pancoat.core.simulation import Simulation

# Table 4.1
L1, L2, L3 = 3.3e-3, 5.1e-3, 10.5e-3
DROP = 0.10
G = 9.81
#: Table 4.3, "tablet using 3-sphere model" column [rad/s]
THESIS = {"A": [0.0, -1.1, -17.6, -43.3, -72.1], "B": [7.3, -5.5, -3.7, -10.3, -30.4]}
OFFSETS = [0.0, 0.25, 0.5, 0.75, 1.0]          # x R1
TILT = {"A": 0.0, "B": 11.25}
K0_SETTINGS = ["mindlin", "song-eq-4.12"]


def particles_text(shape: str = "tablet") -> str:
    """[particles] body lines: "tablet" (exact), "sphere" (equal volume, Fig. 4.18) or a
    member count "10", "26", ... (multi-sphere tablet, exact tablet mass and inertia)."""
    if shape == "sphere":
        from pancoat.core.shapes import TabletGeometry
        d = (6.0 * TabletGeometry(L1, L2, L3).volume / math.pi) ** (1.0 / 3.0)
        return f'shape = "sphere"\ndiameter = {d!r}'
    dims = f"diameter = {L3!r}\ncenter_thickness = {L2!r}\nedge_thickness = {L1!r}"
    if shape == "tablet":
        return 'shape = "tablet"\n' + dims
    return f'shape = "multisphere"\nspheres = {int(shape)}\n' + dims


def scene_text(offset: float, tilt_deg: float, z0: float, v0: float, k0: str, dt=1e-6,
               duration=4e-3, shape: str = "tablet") -> str:
    return f"""
gravity = [0, 0, -9.81]
[run]
duration = {duration!r}
dt = {dt!r}
output_interval = {duration!r}
[material]
density = 1100.0
poisson_ratio = 0.33
restitution = 0.707
loading_stiffness = 2.918e4
friction = 0.4
plastic_limit = 1e-5
tangential_stiffness = "{k0}"
[particles]
{particles_text(shape)}
[[body]]
position = [0.0, 0.0, 0.0]
fixed = true
[[body]]
position = [0.0, {offset!r}, {z0!r}]
velocity = [0.0, 0.0, {-v0!r}]
orientation = {{ axis = [1.0, 0.0, 0.0], angle_deg = {tilt_deg!r} }}
"""


def rigid_impact_case_a(offset_r1: float, mu: float = 0.4, e: float = 0.707) -> tuple[float, float]:
    """Independent check of case A: a rigid-body impact with restitution e, solved in
    closed form, returning the spin about x (frictionless, Coulomb friction mu) [rad/s].

    Both tablets flat, so the caps touch: the normal runs through the two cap-sphere
    centres (0,0,-Z) and (0, X, zc+Z), |c2 - c1| = 2 R2.  Planar motion in y-z, spin
    about x.  With friction the impulse first tries to stop tangential slip at the
    contact (stick); if that needs more than mu times the normal impulse, it slides.
    """
    from pancoat.core.shapes import TabletGeometry
    g = TabletGeometry(L1, L2, L3)
    m = g.mass(1100.0)
    i_x = g.inertia(1100.0)[0]
    r2, z = g.cap_radius, g.cap_offset
    x = offset_r1 * g.band_radius
    dz = math.sqrt((2 * r2) ** 2 - x * x)          # c2 - c1 along z at first touch
    n = np.array([x, dz]) / (2 * r2)               # (y, z), lower -> upper
    t = np.array([n[1], -n[0]])
    c2 = np.array([x, dz - z])                     # upper cap-sphere centre (c1 = (0, -Z))
    centre = c2 - np.array([0.0, z])               # upper tablet centre = c2 - Z e_z
    p = np.array([0.0, -z]) + r2 * n               # contact point
    r = p - centre
    v0 = np.array([0.0, -math.sqrt(2 * G * DROP)])

    def contact_velocity_change(P):                # dv_c per impulse P, and the spin change
        dw = (r[0] * P[1] - r[1] * P[0]) / i_x
        return P / m + dw * np.array([-r[1], r[0]]), dw

    vn0 = v0 @ n
    # frictionless
    a_n = contact_velocity_change(n)[0] @ n
    jn = -(1 + e) * vn0 / a_n
    w_free = contact_velocity_change(jn * n)[1]
    # stick: final normal velocity -e vn0, final tangential velocity 0
    cols = [contact_velocity_change(n)[0], contact_velocity_change(t)[0]]
    A = np.array([[cols[0] @ n, cols[1] @ n], [cols[0] @ t, cols[1] @ t]])
    rhs = np.array([-(1 + e) * vn0, -(v0 @ t)])
    pn, pt = np.linalg.solve(A, rhs)
    if abs(pt) > mu * pn:                          # slides: Coulomb impulse against the slip
        # the tangential impulse is fixed at mu pn against the slip; solve the normal one
        sgn = math.copysign(1.0, v0 @ t)
        d = n - sgn * mu * t
        pn = -(1 + e) * vn0 / (contact_velocity_change(d)[0] @ n)
        pt = -sgn * mu * pn
    w_fric = contact_velocity_change(pn * n + pt * t)[1]
    return float(w_free), float(w_fric)


def _touching(sim) -> bool:
    return int(np.sum(sim.counts())) > 0


def rebound(offset_r1: float, case: str, k0: str, dt: float = 1e-6, shape: str = "tablet",
            v_contact: float | None = None, timed: int = 0) -> dict:
    """One drop; returns the spin about x after the rebound and the rebound speed.

    ``v_contact``: the speed at first touch (default that of the 10 cm drop).
    ``timed`` > 0: also run the drop that many more times as one engine call of the
    same number of steps (no per-step Python) and report the fastest as engine_seconds;
    ``max_pair_contacts`` is the most particle-particle contacts at once (members, for a
    multi-sphere tablet: Table 4.3's numbers in parentheses)."""
    r1 = math.sqrt((L3 / 2) ** 2 + (L1 / 2) ** 2)
    x = offset_r1 * r1
    z0 = L2 / 2 + r1 + 2e-4          # the moving tablet's lowest point is within R1 of its centre
    if v_contact is None:
        v_contact = math.sqrt(2 * G * DROP)
    # pass 1: where does it touch?
    sim = Simulation(load_scene(scene_text(x, TILT[case], z0, v_contact, k0, dt, shape=shape)))
    while not _touching(sim) and sim.step < 200000:
        sim.run(1)
    z_touch = float(sim.state["position"][1, 2])
    # pass 2: start with the speed that makes the fall to z_touch a 10 cm drop
    v0 = math.sqrt(max(v_contact ** 2 - 2 * G * (z0 - z_touch), 0.0))
    text = scene_text(x, TILT[case], z0, v0, k0, dt, shape=shape)
    sim = Simulation(load_scene(text))
    t0 = time.perf_counter()
    touched = False
    most = 0
    first = 0
    while sim.step < 400000:
        sim.run(1)
        c = sim.counts()
        most = max(most, int(c[0] + c[1] + c[2]) if len(c) == 5 else int(c[0]))
        now = int(np.sum(c)) > 0
        if now:
            if not touched:
                first = sim.step
            touched = True
        elif touched:
            break
    wall = time.perf_counter() - t0
    w = sim.state["omega_world"][1]
    v = sim.state["velocity"][1]
    out = dict(case=case, offset=offset_r1, k0=k0, shape=shape, spin_x=float(w[0]),
               spin=float(np.linalg.norm(w)), rebound_vz=float(v[2]), wall_seconds=wall,
               contact_steps=sim.step, touch_steps=sim.step - first + 1, max_pair_contacts=most)
    if timed > 0:
        # the thesis's computational time: contact and full rebound, so the approach
        # (free flight) runs untimed and the touching steps in one engine call
        best = math.inf
        for _ in range(timed):
            s2 = Simulation(load_scene(text))
            s2.run(first - 1)
            t1 = time.perf_counter()
            s2.run(sim.step - first + 1)
            best = min(best, time.perf_counter() - t1)
        out["engine_seconds"] = best
    return out


def run_all(dt=1e-6):
    rows = []
    for k0 in K0_SETTINGS:
        for case in ("A", "B"):
            for k, off in enumerate(OFFSETS):
                r = rebound(off, case, k0, dt)
                r["thesis"] = THESIS[case][k]
                rows.append(r)
    return rows


def _rel(ours, theirs):
    if theirs == 0:
        return "   n/a"
    return f"{100 * (ours - theirs) / abs(theirs):+6.0f}%"


def main(args) -> int:
    t0 = time.perf_counter()
    rows = run_all()
    wall = time.perf_counter() - t0
    if getattr(args, "json", False):
        json.dump(dict(rows=rows, wall_seconds=wall), sys.stdout, indent=1)
        print()
        return 0
    print("Table 4.3: spin about x after a 10 cm drop onto a fixed tablet (rad/s; - = clockwise)")
    print("420 mg tablet (3.3/5.1/10.5 mm), Table 4.1 conditions, dt = 1e-6 s")
    for case in ("A", "B"):
        print(f"\ncase {case} ({'same orientation' if case == 'A' else 'moving tablet tilted 11.25 deg about x'})")
        print(f"  {'X':>6}  {'thesis':>8}  " + "  ".join(f"{k:>14} {'diff':>6}" for k in K0_SETTINGS)
              + "   wall s/drop" + ("   rigid-body: mu=0 / mu=0.4" if case == "A" else ""))
        for k, off in enumerate(OFFSETS):
            line = f"  {off:>4.2f}R1  {THESIS[case][k]:8.1f}  "
            ws = []
            for k0 in K0_SETTINGS:
                r = next(r for r in rows if r["case"] == case and r["offset"] == off and r["k0"] == k0)
                line += f"{r['spin_x']:14.1f} {_rel(r['spin_x'], r['thesis'])}  "
                ws.append(r["wall_seconds"])
            extra = ""
            if case == "A":
                w0, w1 = rigid_impact_case_a(off)
                extra = f"   {w0:10.1f} / {w1:6.1f}"
            print(line + f"  {np.mean(ws):8.3f}" + extra)
    print("\nrigid-body: an independent closed-form impact of two rigid tablets (restitution 0.707,")
    print("normal through the cap-sphere centres, Coulomb friction sticking or sliding). Our DEM")
    print("values sit at the friction estimate; the dissertation's are 10-100x smaller than both.")
    print(f"\ntotal wall time {wall:.1f} s")
    return 0


# ----------------------------------------------------------------- multi-sphere tablets
#: Table 4.3, multi-sphere columns [rad/s] (10, 26, 66, 178 spheres); in parentheses in
#: the text: sphere-sphere contacts per tablet contact
THESIS_MULTI = {
    "A": {10: [0.0, -36.5, -49.9, -69.1, -90.7], 26: [0.0, -35.3, -71.2, -101.7, -117.0],
          66: [0.0, -52.3, -78.2, -102.7, -117.5], 178: [0.0, -47.0, -81.6, -114.5, -130.7]},
    "B": {10: [-4.47, -44.5, -19.6, -28.4, -53.8], 26: [54.2, 15.5, -50.7, -90.6, -103.4],
          66: [48.5, 7.7, -35.3, -61.5, -105.9], 178: [43.2, 1.14, -25.2, -73.8, -101.2]},
}
THESIS_MULTI_CONTACTS = {
    "A": {10: [1, 1, 2, 2, 1], 26: [1, 11, 9, 7, 3], 66: [1, 13, 11, 11, 5], 178: [1, 20, 16, 16, 18]},
    "B": {10: [1, 1, 2, 1, 1], 26: [11, 11, 9, 9, 5], 66: [13, 13, 13, 9, 9], 178: [16, 16, 16, 18, 16]},
}
MULTI_COUNTS = (10, 26, 66, 178)
#: Fig. 4.18's timing case: v0 = (0, 0, -1.18) m/s at first touch, X = 3R1/4, both flat
FIG_4_18_SPEED = 1.18


def run_multisphere(k0: str = "mindlin", timed: int = 20, log=None) -> dict:
    """Table 4.3 A and B for the exact tablet and each multi-sphere tablet, and the Fig.
    4.18 timing case (plus the equal-volume sphere)."""
    rows = []
    for case in ("A", "B"):
        for k, off in enumerate(OFFSETS):
            for shape in ("tablet",) + tuple(str(n) for n in MULTI_COUNTS):
                if log is not None:
                    log(f"case {case}, X = {off:g} R1, {shape}")
                r = rebound(off, case, k0, shape=shape, timed=3)
                r["thesis"] = (THESIS[case][k] if shape == "tablet" else THESIS_MULTI[case][int(shape)][k])
                r["thesis_contacts"] = (1 if shape == "tablet" else THESIS_MULTI_CONTACTS[case][int(shape)][k])
                rows.append(r)
    timing = []
    for shape in ("sphere", "tablet") + tuple(str(n) for n in MULTI_COUNTS):
        if log is not None:
            log(f"Fig. 4.18 timing, {shape}")
        timing.append(rebound(0.75, "A", k0, shape=shape, v_contact=FIG_4_18_SPEED, timed=timed))
    return dict(k0=k0, rows=rows, timing=timing)


def main_multisphere(args) -> int:
    t0 = time.perf_counter()
    log = None if getattr(args, "json", False) else (lambda s: print("  " + s, file=sys.stderr, flush=True))
    res = run_multisphere(log=log)
    res["wall_seconds"] = time.perf_counter() - t0
    if getattr(args, "json", False):
        json.dump(res, sys.stdout, indent=1)
        print()
        return 0
    rows = res["rows"]
    print("Table 4.3 with multi-sphere tablets: spin about x after a 10 cm drop onto a fixed")
    print("identical body (rad/s; - = clockwise); K0 = mindlin, dt = 1e-6 s, Table 4.1 conditions.")
    print("Clumps: members placed by core/multisphere.py, the exact tablet's mass and inertia.")
    print("ours / thesis; (most member contacts at once, ours / thesis); ms/drop: engine time from")
    print("first touch to full rebound, fastest of 3, mean over the 5 offsets")
    for case in ("A", "B"):
        print(f"\ncase {case} ({'same orientation' if case == 'A' else 'moving tablet tilted 11.25 deg about x'})")
        print(f"  {'X':>6}  " + "  ".join(f"{s:>22}" for s in ["exact tablet"] + [f"{n} spheres" for n in MULTI_COUNTS]))
        for off in OFFSETS:
            line = f"  {off:>4.2f}R1  "
            for shape in ("tablet",) + tuple(str(n) for n in MULTI_COUNTS):
                r = next(r for r in rows if r["case"] == case and r["offset"] == off and r["shape"] == shape)
                cell = f"{r['spin_x']:6.1f}/{r['thesis']:6.1f}"
                if shape != "tablet":
                    cell += f" ({r['max_pair_contacts']}/{r['thesis_contacts']})"
                line += f"{cell:>22}  "
            print(line)
        print(f"  {'ms/drop':>6} " + "  ".join(
            f"{1e3 * np.mean([r['engine_seconds'] for r in rows if r['case'] == case and r['shape'] == s]):22.3f}"
            for s in ("tablet",) + tuple(str(n) for n in MULTI_COUNTS)))
    print("\nFig. 4.18 timing case (v = (0, 0, -1.18) m/s at touch, X = 3R1/4, both flat): engine time")
    print("from first touch to full rebound, fastest of 20 (one engine call, no per-step Python)")
    base = next(t for t in res["timing"] if t["shape"] == "tablet")["engine_seconds"]
    print(f"  {'shape':>22} {'steps':>7} {'engine s':>10} {'us/step':>8} {'x tablet':>9} {'spin_x':>8} {'contacts':>9}")
    for t in res["timing"]:
        name = {"sphere": "equal-volume sphere", "tablet": "exact tablet"}.get(t["shape"], f"{t['shape']} spheres")
        print(f"  {name:>22} {t['touch_steps']:7d} {t['engine_seconds']:10.5f} "
              f"{1e6 * t['engine_seconds'] / t['touch_steps']:8.2f} "
              f"{t['engine_seconds'] / base:9.2f} {t['spin_x']:8.1f} {t['max_pair_contacts']:9d}")
    print("\nThe thesis gives Fig. 4.18 only as a chart (tablet ~1.5x a sphere; 66 and 178 spheres")
    print("'much larger'); its numbers are not in the text.")
    print(f"\ntotal wall time {res['wall_seconds']:.1f} s (machine shared: timings are indicative)")
    return 0
