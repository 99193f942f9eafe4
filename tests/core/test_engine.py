"""Engine physics: what the integrator and the force laws guarantee."""
import math

import numpy as np
import pytest

from factories import FLOOR, TABLET_420MG, scene_path, scene_toml, sphere
from pancoat.core.contact import _probe
from pancoat.core.scene import load_scene
from pancoat.core.simulation import NumericalFailure, Simulation

def scene(bodies, particles=TABLET_420MG, floor=True, material=None, run=None, gravity=(0, 0, -9.81), drum=None):
    """Bodies (dicts of [[body]] keys) over a floor at z = 0 (or none), run for 1 s."""
    return load_scene(scene_toml(gravity=gravity, run={"duration": 1.0} | (run or {}), material=material or {},
                                 particles=particles, floor=FLOOR if floor else None, drum=drum,
                                 bodies=bodies))


def touching(sim):
    return int(np.sum(sim.counts())) > 0


def test_free_fall_matches_g_t2_over_2():
    sim = Simulation(scene([{"position": [0, 0, 1.0], "velocity": [0.3, 0, 0.5]}], floor=False,
                           run={"dt": 1e-4}))
    sim.run(2000)
    t = sim.time
    x = sim.state["position"][0]
    assert t == pytest.approx(0.2)
    assert x[0] == pytest.approx(0.3 * t, rel=1e-12)
    assert x[2] == pytest.approx(1.0 + 0.5 * t - 0.5 * 9.81 * t * t, rel=1e-12)


def drop_flat(dt=1e-6, restitution=0.707, friction=0.4):
    """A 420 mg tablet falls flat onto the floor; returns (v_in, v_out, contact_time, sim)."""
    half = 0.0051 / 2
    sim = Simulation(scene([{"position": [0, 0, half + 1e-4], "velocity": [0, 0, -1.0]}],
                           material={"restitution": restitution, "friction": friction}, run={"dt": dt}))
    def pushed():
        return abs(sim.state["force_torque"][0, 2]) > 0.0

    while not pushed():
        v_in = -sim.state["velocity"][0, 2]
        sim.run(1)
    # the contact lasts while the floor pushes: the latching spring unloads to zero force
    # at the residual overlap delta0 > 0, after which the tablet flies off force-free
    steps = 0
    while pushed():
        sim.run(1)
        steps += 1
    while touching(sim):
        sim.run(1)
    v_out = sim.state["velocity"][0, 2]
    return v_in, v_out, steps * sim.dt, sim


def test_flat_drop_restitution_and_contact_time():
    v_in, v_out, t_contact, sim = drop_flat()
    m = sim.state["mass"][0]
    k1 = 2.918e4
    e = 0.707
    assert v_out / v_in == pytest.approx(e, rel=0.01)
    t_theory = 0.5 * math.pi * math.sqrt(m / k1) * (1 + e)
    assert t_contact == pytest.approx(t_theory, rel=0.02)
    # a flat drop must not spin the tablet
    assert np.max(np.abs(sim.state["omega_world"][0])) < 1e-6


def test_elastic_drop_restitution_one():
    v_in, v_out, _, _ = drop_flat(restitution=1.0)
    assert v_out / v_in == pytest.approx(1.0, rel=0.005)


def test_momentum_conserved_in_free_collision():
    # two tablets, no gravity, no walls, oblique impact with spin and friction
    sim = Simulation(scene([
        {"position": [0, 0, 0], "velocity": [0.2, 0, 0], "angular_velocity": [0, 5, 1],
         "orientation": {"axis": [1, 1, 0], "angle_deg": 30}},
        {"position": [0.0115, 0.002, 0.001], "velocity": [-0.3, 0.05, 0],
         "orientation": {"axis": [0, 1, 0], "angle_deg": 70}}],
        floor=False, gravity=[0, 0, 0], run={"dt": 2e-6}))
    m = sim.state["mass"]
    p0 = (m[:, None] * sim.state["velocity"]).sum(axis=0)
    hit = False
    for _ in range(20000):
        sim.run(1)
        hit = hit or touching(sim)
        if hit and not touching(sim):
            break
    assert hit, "the tablets never touched: the test set-up is wrong"
    p1 = (m[:, None] * sim.state["velocity"]).sum(axis=0)
    scale = np.abs(m[:, None] * sim.state["velocity"]).sum()
    assert np.all(np.abs(p1 - p0) <= 1e-12 * scale)
    # and the collision did change the velocities
    assert abs(sim.state["velocity"][0, 0] - 0.2) > 1e-3


ELASTIC = {"restitution": 1.0, "friction": 0.0, "wall_friction": 0.0}


def elastic_tumbler(spin, angle_deg, floor=True):
    return Simulation(scene([{"position": [0, 0, 0.012], "velocity": [0.05, 0.02, 0],
                              "angular_velocity": list(spin),
                              "orientation": {"axis": [1, 0.3, 0], "angle_deg": angle_deg}}],
                            material=ELASTIC, floor=floor))


# Six tumbling starts.  Each bounce's error is of either sign (a contact starts and ends
# between steps), so over 100 bounces it adds up like a random walk; a single start could
# pass by luck.  With dt = auto taken from the tablet's mass alone (a rim contact then had
# 27 steps) the worst start of these six drew 0.65 %, and 5 of 12 such starts broke 0.5 %.
TUMBLES = [((7 + k, -3 + 0.5 * k, 11 - k), 40 + 3 * k) for k in range(0, 12, 2)]


@pytest.mark.slow
@pytest.mark.parametrize("spin, angle_deg", TUMBLES)
def test_energy_drift_elastic_frictionless_bounces(spin, angle_deg):
    """e = 1, mu = 0, dt = auto: a tumbling tablet bouncing on the floor keeps its energy."""
    sim = elastic_tumbler(spin, angle_deg)
    e0 = sum(sim.energy())
    bounces, was = 0, False
    worst = 0.0
    while bounces < 100 and sim.time < 60:
        sim.run(20)
        now = touching(sim)
        if was and not now:
            bounces += 1
        if not now:
            worst = max(worst, abs(sum(sim.energy()) - e0) / e0)
        was = now
    assert bounces == 100
    assert worst < 0.005


def test_energy_is_read_at_one_time_level():
    """In free flight leapfrog is exact for gravity, so the energy read-out must not move.
    Taken with the potential at x(n+1) beside the kinetic energy at v(n+1/2) it drifted by
    m g^2 dt^2 / 2 a step (4.6e-4 of it over these 20,000 steps)."""
    sim = elastic_tumbler((7, -3, 11), 40, floor=False)
    e0 = sum(sim.energy())
    sim.run(20000)
    assert abs(sum(sim.energy()) - e0) < 1e-10 * e0   # rounding: ~1e-12


def test_dt_auto_resolves_a_rim_landing():
    """dt = auto is 1/50 of the shortest contact, and a rim contact is shorter than a flat
    one: its lever arm lowers the effective mass (126 mg against the 420 mg tablet's
    421.6 mg), so it lasts 0.55 of the time.  Tilted 30 degrees, a tablet lands on its rim
    (taken from the mass alone, dt = auto gave this landing 31 steps)."""
    sim = Simulation(scene([{"position": [0, 0, 0.0075], "velocity": [0, 0, -0.3],
                             "orientation": {"axis": [1, 0, 0], "angle_deg": 30}}], material=ELASTIC))
    rim_column = list(sim.count_columns).index("particle-wall rim")
    steps, on_rim, was = 0, 0, False
    while True:
        sim.run(1)
        now = touching(sim)
        steps += now
        on_rim += int(sim.counts()[rim_column] > 0)
        if was and not now:
            break
        was = now
    assert on_rim == steps           # the whole contact is on the rim
    assert steps >= 45


def test_same_seed_one_thread_bit_identical():
    text = open(scene_path("default.toml")).read()

    def go():
        sim = Simulation(load_scene(text, overrides=["particles.count=60", "run.threads=1"]))
        sim.run(400)
        return sim.frame()

    a, b = go(), go()
    for k in ("position", "orientation", "velocity", "angular_velocity"):
        assert np.array_equal(a[k], b[k]), k


def test_huge_dt_is_caught_with_a_clear_failure():
    # leapfrog on a linear spring is stable only for dt < 2 sqrt(m/k1) = 2.4e-4 s here;
    # 1e-3 s drives the tablet 40 % of its size into the floor in one step
    sim = Simulation(scene([{"position": [0, 0, 0.003], "velocity": [0, 0, -2]}], run={"dt": 1e-3}))
    with pytest.raises(NumericalFailure) as err:
        sim.run(400)
    assert "run.dt" in str(err.value)
    # the state is finite: the guard stopped before garbage
    assert np.all(np.isfinite(sim.state["position"]))


def test_sphere_drum_carries_bed_up_the_rising_wall():
    """A turning drum drags the bed up the side its wall moves towards (moving walls work).

    omega = +y: the wall velocity omega e_y x p is -omega R e_x at the bottom, so the bed's
    centre of mass moves to x < 0; in a drum at rest it stays centred.
    """
    def drum(rpm):
        return scene_toml(run={"dt": 2e-5}, material={"friction": 0.5}, particles=sphere(0.008) | {"count": 60},
                          drum={"diameter": 0.2, "width": 0.03, "speed_rpm": rpm})

    com = {}
    for rpm in (0, 20):
        sim = Simulation(load_scene(drum(rpm)))
        sim.run(int(1.0 / 2e-5))
        com[rpm] = sim.state["position"][:, 0].mean()
    assert abs(com[0]) < 2e-3
    assert com[20] < -5e-3


def test_energy_growth_without_a_source_is_caught():
    """A resting tablet on a linear spring (e = 1) stepped just beyond leapfrog's stability
    limit 2 sqrt(m/k1) = 2.4e-4 s: the oscillation grows from nothing, and the energy
    check trips long before the overlap is large or anything is non-finite."""
    half = 0.0051 / 2
    sim = Simulation(scene([{"position": [0, 0, half - 1.4e-7]}], material={"restitution": 1.0}, run={"dt": 3e-4}))
    with pytest.raises(NumericalFailure) as err:
        for _ in range(2000):
            sim.run(1)
    assert "energy grew" in str(err.value)
    assert np.all(np.isfinite(sim.state["position"]))
    # and the same tablet at a stable dt rests quietly
    sim = Simulation(scene([{"position": [0, 0, half - 1.4e-7]}], material={"restitution": 1.0}, run={"dt": 1e-5}))
    for _ in range(200):
        sim.run(10)


def test_free_sphere_spin_turns_orientation_by_omega_t():
    w = np.array([3.0, -4.0, 12.0])            # |w| = 13 rad/s
    sim = Simulation(scene([{"position": [0, 0, 0], "angular_velocity": [3.0, -4.0, 12.0]}],
                           particles=sphere(0.01), floor=False, gravity=[0, 0, 0], run={"dt": 1e-4}))
    sim.run(1000)                                # t = 0.1 s: 1.3 rad about w/|w|
    q = sim.state["orientation"][0]
    angle = 13.0 * sim.time
    axis = w / 13.0
    want = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    assert np.allclose(q, want, atol=1e-12)
    assert np.allclose(sim.state["omega_world"][0], w, rtol=0, atol=1e-12)


def correctly_rounded_cbrt(x: float) -> float:
    """The double nearest to x^(1/3) (x >= 0), by exact integer arithmetic: a first guess
    moves one double at a time until x lies between the cubes of the midpoints to its two
    neighbours.  A midpoint has an odd significand of 54 bits, so its cube is never a
    double: there are no ties.  The guess (libm's pow) only sets where the walk starts."""
    if x == 0.0:
        return 0.0
    p, q = x.as_integer_ratio()

    def cube_below_x(c, d):                  # ((c + d) / 2)^3 < x, exactly
        (a, b), (u, v) = c.as_integer_ratio(), d.as_integer_ratio()
        return (a * v + u * b) ** 3 * q < p * (2 * b * v) ** 3

    c = x ** (1.0 / 3.0)
    while True:
        up, down = math.nextafter(c, math.inf), math.nextafter(c, 0.0)
        if cube_below_x(c, up):
            c = up
        elif not cube_below_x(c, down):
            c = down
        else:
            return c


def test_tangential_law_cube_root_is_accurate():
    """The friction law's own cube root (core/_laws.pxd: faster than libm's) is within one
    ulp of the correctly rounded root over [1e-30, 1], and exact at 0 and 1.

    The bound is the algorithm's, not one machine's: after the Halley steps y is ~30 ulps
    from the root, the Newton step squares that away, and what is left is rounding: y*y*y
    (2 roundings, ~2/3 ulp of the root once divided by 3y^2) and the last subtraction
    (1/2 ulp), so |y - root| < 1.2 ulp and |y - correctly rounded| < 1.7 ulp: at most one
    double apart.  A fused y*y*y - x (an FMA build) only rounds less.  Below 1e-30 (where
    the stiffness is nil) the law hands x to libm's cbrt, which is not correctly rounded
    either (3 ulps here, glibc on x86-64): that branch is held to 4 ulps."""
    P = _probe
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.random(200000), 10.0 ** rng.uniform(-40, 0, 20000),
                        [0.0, 1.0, 0.5, 1e-30, 1e-31, np.nextafter(1.0, 0.0)]])
    y = P.cube_root_unit(x)
    ref = np.array([correctly_rounded_cbrt(float(v)) for v in x])
    ours = x >= 1e-30
    assert np.all(np.abs(y - ref)[ours] <= np.spacing(ref[ours]))
    assert np.all(np.abs(y - ref)[~ours] <= 4 * np.spacing(ref[~ours]))
    assert y[x == 0.0][0] == 0.0 and y[x == 1.0][0] == 1.0
    # the reference itself gives back c from c^3 where that cube is a double (c with a
    # 17-bit significand: c^3 has at most 51 bits)
    c = rng.integers(1, 2 ** 17, 200) * 2.0 ** -17
    assert all(correctly_rounded_cbrt(float(v) ** 3) == v for v in c)


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["tablet", "sphere"])
def test_pairs_kept_apart_by_the_motion_budget_change_nothing(shape):
    """A dry pair proven apart is not evaluated again until the motion budget says it may
    have closed.  If that budget were too small a contact would start late and the run
    would differ: the run must equal, bit for bit, one that evaluates every listed pair
    every step, while evaluating far fewer."""
    from pancoat.bench import drum_scene
    states, evals = [], []
    for wait in (True, False):
        sim = Simulation(load_scene(drum_scene(shape, 300)))
        sim.engine.wait_apart = wait
        sim.engine.set_threads(1)
        p0 = sim.engine.pair_evals
        sim.run(40000)     # the random fill falls and lands: contacts start and end
        assert sim.engine.counts()[:3].sum() > 100
        evals.append(sim.engine.pair_evals - p0)
        states.append(np.concatenate([np.ravel(sim.state[k]) for k in
                                      ("position", "velocity", "orientation", "omega_body")]))
    assert np.array_equal(states[0], states[1])
    assert evals[0] < 0.8 * evals[1], evals


@pytest.mark.parametrize("shape", ["tablet", "sphere"])
def test_two_threads_agree_with_one(shape):
    """Two threads split the listed pairs and the bodies between them and sum their
    forces in their own buffers: the same step as one thread up to the order of the
    sums.  From one landed bed (many contacts), 300 steps on one and on two threads
    agree to round-off, and a thread's share of pairs or walls that went missing would
    show at once (a granular bed is chaotic, so the comparison is kept short).  The bound
    is round-off grown by that chaos: one rounding can flip a discrete choice (a
    renewal, a feature on a region's boundary), and one build reached 2e-12 m after
    300 steps.  A missing share moves bodies by 1e-5 m or more in 300 steps (gravity
    alone, without the walls' share)."""
    from pancoat.bench import drum_scene
    text = drum_scene(shape, 300)
    base = Simulation(load_scene(text))
    base.engine.set_threads(1)
    base.run(30000)
    out = []
    for threads in (1, 2):
        sim = Simulation(load_scene(text))
        for k, v in sim.state.items():
            np.copyto(v, base.state[k])
        sim.engine.set_threads(threads)
        sim.run(300)
        out.append((np.array(sim.state["position"]), sim.engine.counts()))
    assert out[0][1][:3].sum() > 150
    assert np.array_equal(out[0][1], out[1][1])
    assert np.max(np.abs(out[0][0] - out[1][0])) < 1e-9


def test_hertz_sphere_against_the_drum_wall_takes_the_concave_radius():
    """A Hertz sphere (e = 1, no gravity, no friction) bouncing off the inside of the drum:
    the contact lasts 2.9432 delta_max / v0 (Hertz), with the stiffness of the concave
    contact, 1/R* = 1/r - 1/R_drum.  With R* = r it would last 1.7 % longer."""
    r, E, nu, rho, v0, R = 0.004, 1e7, 0.3, 1200.0, 0.5, 0.05
    sim = Simulation(scene([{"position": [R - r - 1e-5, 0, 0], "velocity": [v0, 0, 0]}],
                           floor=False, particles=sphere(2 * r), gravity=[0, 0, 0], run={"dt": 1e-7},
                           material={"normal_model": "hertz", "youngs_modulus": E, "poisson_ratio": nu,
                                     "restitution": 1.0, "friction": 0.0, "wall_friction": 0.0, "density": rho},
                           drum={"diameter": 2 * R, "width": 0.1, "speed_rpm": 0.0}))
    steps, started = 0, False
    while steps < 100000:
        sim.run(1)
        if abs(sim.state["force_torque"][0, 0]) > 0.0:
            started = True
            steps += 1
        elif started:
            break
    m = rho * 4.0 / 3.0 * np.pi * r ** 3
    K = 4.0 / 3.0 * E / (2.0 * (1.0 - nu ** 2)) * np.sqrt(1.0 / (1.0 / r - 1.0 / R))
    t_hertz = 2.9432 * (5.0 * m * v0 ** 2 / (4.0 * K)) ** 0.4 / v0
    assert steps * 1e-7 == pytest.approx(t_hertz, rel=2e-3)
    assert sim.state["velocity"][0, 0] == pytest.approx(-v0, rel=1e-6)
