"""Mixing analysis on known cases: the Lacey formula on hand-counted cells; a bed whose
positions are reshuffled every frame (M = 1 within the scatter its cell counts give), a
bed that never moves (M = 0 to rounding), a bed re-placed by a known schedule (M tracks
f (2 - f), t90 found between frames); an axial random walk between reflecting walls
(D recovered, the fit stopping short of saturation); and analyze_mixing on HDF5 files
written here in the run layout, including ones with too few frames and particles."""
import json
import math

import h5py
import numpy as np
import pytest

from pancoat.core import mixing as X

R, W, D_SPHERE = 0.06, 0.04, 0.004        # drum radius and width, sphere diameter [m]
SCENE = f"""
[particles]
shape = "sphere"
diameter = {D_SPHERE}

[drum]
diameter = {2 * R}
width = {W}
speed_rpm = 20.0
"""


def bed(n, seed=0):
    """n centres spread at random over the lower half of the drum, clear of its walls."""
    rng = np.random.default_rng(seed)
    out = np.empty((0, 3))
    while len(out) < n:
        p = np.column_stack([rng.uniform(-R, R, 2 * n), rng.uniform(-W / 2, W / 2, 2 * n) * 0.9,
                             rng.uniform(-R, 0, 2 * n)])
        out = np.vstack([out, p[np.hypot(p[:, 0], p[:, 2]) < R - D_SPHERE]])
    return out[:n]


def write_run(path, frames, time, rotation_start, scene=SCENE):
    """A run file with the layout core/io.py writes, as far as the mixing analysis reads it."""
    frames = np.asarray(frames, float)
    with h5py.File(path, "w") as f:
        f.attrs["scene"] = scene
        f.attrs["rotation_start"] = rotation_start
        p = f.create_group("particles")
        p.create_dataset("fixed", data=np.zeros(frames.shape[1], bool))
        p.create_dataset("mass", data=np.full(frames.shape[1], 1e-4))
        fr = f.create_group("frames")
        fr.create_dataset("time", data=np.asarray(time, float))
        fr.create_dataset("position", data=frames, chunks=(1,) + frames.shape[1:])
    return path


def strict_json(d):
    return json.loads(json.dumps(d, allow_nan=False))


# ------------------------------------------------------------------- the formula
def test_lacey_on_hand_counted_cells():
    # two pure cells of 4: segregated, M = 0
    assert X.lacey([4, 4], [4, 0]).index == pytest.approx(0.0, abs=1e-15)
    # two cells of 4 holding 2 + 2 each: s^2 = 0, M = s0^2 / (s0^2 - s0^2 / 4) = 4/3
    s = X.lacey([4, 4], [2, 2])
    assert s.index == pytest.approx(4.0 / 3.0) and s.share == 0.5 and s.mean_count == 4.0 and s.cells == 2
    # 6 and 3 particles with 4 and 1 coloured: p = 5/9, s^2 = (6 (2/3 - p)^2 + 3 (1/3 - p)^2) / 9
    p = 5 / 9
    s2 = (6 * (4 / 6 - p) ** 2 + 3 * (1 / 3 - p) ** 2) / 9
    s0 = p * (1 - p)
    assert X.lacey([6, 3], [4, 1]).index == pytest.approx((s0 - s2) / (s0 - s0 / 4.5), rel=1e-12)
    # a cell under the minimum count is left out; nothing left or one colour only: nan
    assert X.lacey([4, 4, 2], [4, 0, 1]).particles == 8
    assert math.isnan(X.lacey([2, 1], [1, 0]).index) and math.isnan(X.lacey([5, 5], [0, 0]).index)


def test_time_to_mixed_interpolates_between_frames():
    assert X.time_to_mixed([0, 1, 2], [0.0, 0.8, 1.0]) == pytest.approx(1.5)
    assert X.time_to_mixed([0, 1, 2], [0.95, 0.5, 1.0]) == 0.0          # mixed from the start
    assert X.time_to_mixed([0, 1, 2], [0.0, np.nan, 0.95]) == 2.0       # undefined frame before: its own time
    assert math.isnan(X.time_to_mixed([0, 1, 2], [0.0, 0.5, 0.89]))


# ------------------------------------------------------------------- the index
@pytest.mark.parametrize("kind", ["axial", "side"])
def test_reshuffled_positions_give_one_within_the_scatter_of_the_cell_counts(kind):
    """Positions permuted among the particles every frame: a random bed on fixed cells.
    For K cells of N particles, E[s^2] = p (1 - p) (K - 1) / (N - 1) (a 2 x K table with
    fixed margins), so E[M] = (1 - (K - 1) / (N - 1)) / (1 - K / N), with scatter
    sqrt(2 / K) / (n - 1)."""
    n, frames, cell = 6000, 40, 3 * D_SPHERE
    pos = bed(n)
    colour, _, origin, _ = X.colour_halves(pos, kind)
    rng = np.random.default_rng(1)
    m = []
    for _ in range(frames):
        s = X.lacey_frame(pos[rng.permutation(n)], colour, cell, origin)
        m.append(s.index)
    # every cell holds >= MIN_CELL_COUNT here? then the counts are the same each frame
    keys = X.cell_of(pos, cell, origin)
    counts = np.bincount(keys)
    used = counts >= X.MIN_CELL_COUNT
    k, nn = int(used.sum()), int(counts[used].sum())
    expected = (1 - (k - 1) / (nn - 1)) / (1 - k / nn)
    sd = X.random_lacey_sd(k, nn / k)
    assert 0.003 < sd < 0.02                                   # about 25 particles per cell
    m = np.array(m)
    assert abs(m.mean() - expected) < 4 * sd / math.sqrt(frames)
    assert np.all(np.abs(m - expected) < 5 * sd)
    assert m.std() == pytest.approx(sd, rel=0.4)              # the scatter is the one derived


def test_a_bed_that_never_moves_stays_at_zero(tmp_path):
    pos = bed(3000)
    path = write_run(tmp_path / "still.h5", [pos] * 6, np.arange(6) * 0.1, 0.1)
    mix = X.analyze_mixing(path)
    for kind in ("axial", "side"):
        c = mix.colourings[kind]
        assert len(c.time) == 5 and c.time[0] == 0.0
        assert np.all(np.abs(c.lacey) < 1e-12)                 # every cell of one colour
        assert math.isnan(c.t90)
    d = strict_json(mix.to_dict())
    assert d["colourings"]["axial"]["t90"] is None
    # the radial split is a cylinder: the cubes straddle it, so its index starts above 0
    assert mix.colourings["radial"].lacey[0] > 0.05


def schedule_sd(f, cells, mean_count, random_sd):
    """Scatter of M for the schedule below: per cell, with a = 1 - m/n the share kept
    (m ~ Bin(n, f)) and e the drawn colours' deviation, (x - p)^2 / s0^2 = a^2 +- 4 a e + ...
    has variance 4 (1 - f)^2 f (1 - f) / n + 4 (1 - f)^2 f / n; over K cells, beside the
    random bed's own scatter."""
    part = 2 * (1 - f) * np.sqrt(f * (2 - f) / (mean_count * cells))
    return np.hypot(part, random_sd)


def test_a_bed_mixed_by_a_known_schedule_tracks_it_and_t90_is_interpolated(tmp_path):
    """Frame t: a share f = 1 - exp(-t / tau) of the particles, drawn afresh, trade places
    among themselves (the others stay).  A cell keeps (1 - f) of its own colour and fills
    the rest from a random sample, so E[s^2] = s0^2 ((1 - f)^2 + f (2 - f) / n) and
    E[M] = f (2 - f) = 1 - exp(-2 t / tau), independent of n; t90 = tau ln(10) / 2."""
    n, tau, dt = 20000, 0.5, 0.05
    pos = bed(n, seed=2)
    rng = np.random.default_rng(3)
    t_rot = np.arange(0.0, 1.5 + 1e-9, dt)
    f = 1.0 - np.exp(-t_rot / tau)
    frames = []
    for share in f:
        p = pos.copy()
        moved = rng.choice(n, size=int(round(share * n)), replace=False)
        p[moved] = pos[rng.permutation(moved)]
        frames.append(p)
    # two settle frames before the drum turns, in another arrangement: not the colouring's
    settle = [pos[rng.permutation(n)], pos[rng.permutation(n)]]
    rot0 = 0.2
    path = write_run(tmp_path / "schedule.h5", settle + frames,
                     np.concatenate([[0.1, 0.15], rot0 + t_rot]), rot0)
    mix = X.analyze_mixing(path)
    assert mix.colouring_time == pytest.approx(rot0) and "start of rotation" in mix.colouring_rule
    t90_true = tau * math.log(10) / 2
    f90 = 1 - math.sqrt(0.1)
    for kind in ("axial", "side"):
        c = mix.colourings[kind]
        np.testing.assert_allclose(c.time, t_rot, atol=1e-12)
        sd = schedule_sd(f, c.cells, c.mean_count, c.random_sd)
        assert np.all(np.abs(c.lacey - f * (2 - f)) < 5 * sd), kind
        # t90: M's scatter there over the slope dM/dt = 0.2 / tau, plus the chord's error
        sd90 = schedule_sd(f90, c.cells[-1], c.mean_count[-1], c.random_sd)
        assert abs(c.t90 - t90_true) < 4 * sd90 / (0.2 / tau) + 0.003, kind
        assert np.min(np.abs(c.t90 - t_rot)) > 1e-6            # between frames: interpolated
        assert c.lacey_final == pytest.approx(1.0, abs=5 * c.random_sd)


# ------------------------------------------------------------ axial dispersion
def random_walk(d_coef, width, n, frames, dt, seed=0):
    """Gaussian steps of variance 2 D dt per frame, reflected at +-width/2, from a uniform start."""
    rng = np.random.default_rng(seed)
    y = np.empty((frames, n))
    y[0] = rng.uniform(-width / 2, width / 2, n)
    for i in range(1, frames):
        v = y[i - 1] + rng.normal(0.0, math.sqrt(2 * d_coef * dt), n)
        for _ in range(2):
            v = np.where(v > width / 2, width - v, v)
            v = np.where(v < -width / 2, -width - v, v)
        y[i] = v
    return y


@pytest.mark.parametrize("d_coef", [1e-5, 5e-5])
def test_axial_random_walk_between_walls_gives_its_d(d_coef):
    width, dt, frames = 0.03, 0.01, 400
    y = random_walk(d_coef, width, 500, frames, dt, seed=int(d_coef * 1e6))
    a = X.axial_dispersion(y, np.arange(frames) * dt)
    assert a.reason == ""
    assert a.D == pytest.approx(d_coef, rel=0.1)
    assert 0 < a.D_err < 0.1 * d_coef and abs(a.D - d_coef) < 3 * a.D_err + 0.02 * d_coef
    assert a.loglog_slope == pytest.approx(1.0, abs=0.1)
    # the saturation is 2 var(y) = W^2 / 6 for the uniform bed
    assert a.saturation == pytest.approx(width ** 2 / 6, rel=0.05)
    # the fit stops where the all-particle MSD is still below 10 % of it (the next lag is
    # above); its end is a fifth of the time a free walk
    # takes to reach W^2 / 6, far from the walls' relaxation time W^2 / (pi^2 D)
    t0, t1 = a.fit_range
    end = int(np.argmin(np.abs(a.tau - t1)))
    assert a.msd[end] <= X.FIT_SATURATION_SHARE * a.saturation < a.msd[end + 1]
    assert t1 < 0.2 * (width ** 2 / 6) / (2 * d_coef) and a.fit_lags >= 5 and t0 == pytest.approx(dt)
    # the walls bend even that early part: a line through all particles reads D low
    sel = (a.tau >= t0) & (a.tau <= t1)
    naive = 0.5 * np.polyfit(a.tau[sel], a.msd[sel], 1)[0]
    assert naive < 0.92 * d_coef


def test_dispersion_needs_enough_frames():
    a = X.axial_dispersion(np.zeros((5, 10)), np.arange(5) * 0.01)
    assert math.isnan(a.D) and "only 5 frames" in a.reason
    # frames so far apart that the MSD is saturated from the first lag
    y = np.random.default_rng(0).uniform(-0.01, 0.01, (30, 200))
    a = X.axial_dispersion(y, np.arange(30) * 1.0)
    assert math.isnan(a.D) and "too far apart" in a.reason


# --------------------------------------------------------------- degenerate runs
def test_few_frames_and_few_particles_warn_and_give_no_nan_in_json(tmp_path):
    pos = bed(12)
    path = write_run(tmp_path / "few.h5", [pos, pos + [0, 0.001, 0], pos], [0.0, 0.1, 0.2], 0.1)
    mix = X.analyze_mixing(path)
    text = " ".join(mix.warnings)
    assert "only 12 moving particles" in text and "no axial dispersion coefficient" in text
    d = strict_json(mix.to_dict())
    assert d["axial_dispersion"]["D"] is None and d["cell_size"] == pytest.approx(3 * D_SPHERE)
    assert len(d["colourings"]["side"]["lacey"]) == 2


def test_cell_size_is_checked_and_the_file_must_be_a_drum_run(tmp_path):
    pos = bed(100)
    path = write_run(tmp_path / "ok.h5", [pos, pos], [0.0, 0.1], 0.0)
    with pytest.raises(ValueError, match="cell_size"):
        X.analyze_mixing(path, cell_size=0.0)
    assert X.analyze_mixing(path, cell_size=0.01).cell_size == 0.01
    no_drum = write_run(tmp_path / "nodrum.h5", [pos], [0.0], 0.0, scene=SCENE.split("[drum]")[0])
    with pytest.raises(X.MixingAnalysisError, match="no \\[drum\\]"):
        X.analyze_mixing(no_drum)
    with pytest.raises(X.MixingAnalysisError, match="cannot read"):
        X.analyze_mixing(tmp_path / "missing.h5")


@pytest.mark.parametrize("shape", ["tablet", "multisphere"])
def test_default_cells_are_three_bounding_diameters_of_a_tablet(tmp_path, shape):
    from pancoat.core.shapes import TabletGeometry
    tablet = dict(diameter=0.008, center_thickness=0.0051, edge_thickness=0.0032)
    keys = "\n".join(f"{k} = {v}" for k, v in tablet.items())
    scene = SCENE.replace(f'shape = "sphere"\ndiameter = {D_SPHERE}', f'shape = "{shape}"\n{keys}\nspheres = 10')
    pos = bed(200)
    mix = X.analyze_mixing(write_run(tmp_path / "t.h5", [pos, pos], [0.0, 0.1], 0.0, scene=scene))
    bounding = 2 * TabletGeometry(**tablet).bounding_radius
    assert bounding > 0.008                                   # the band sphere bulges past L3 / 2
    assert mix.particle_size == pytest.approx(bounding) and mix.cell_size == pytest.approx(3 * bounding)
    assert not mix.warnings or "shape" not in " ".join(mix.warnings)
