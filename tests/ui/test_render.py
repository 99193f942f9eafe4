"""The VTK module on its own: arrays in, an image out."""
import subprocess
import sys

import numpy as np
import pytest

from pancoat.core.shapes import SphereGeometry, TabletGeometry
from pancoat.ui.render import DrumRenderer, DrumView


def bed(n=60, seed=0):
    rng = np.random.default_rng(seed)
    pos = np.c_[rng.uniform(-0.035, 0.035, n), rng.uniform(-0.01, 0.01, n), rng.uniform(-0.045, -0.015, n)]
    q = rng.normal(size=(n, 4))
    return pos, q / np.linalg.norm(q, axis=1)[:, None], rng.uniform(0, 0.2, n)


@pytest.fixture(scope="module")
def tablet_renderer():
    r = DrumRenderer(DrumView.for_geometry(TabletGeometry(3.2e-3, 5.1e-3, 8e-3), 0.05, 0.03), (320, 240))
    yield r
    r.close()


def changed(a, b):
    return float(np.mean(np.any(a != b, axis=2)))


def test_frame_is_a_non_blank_image_of_the_asked_size(tablet_renderer):
    pos, q, v = bed()
    img = tablet_renderer.render(pos, q, v, 0.0, speed_range=(0, 0.2))
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    # many distinct colours (shaded, speed-coloured tablets), not a flat background
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200 and img.std() > 20
    empty = tablet_renderer.render(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), 0.0)
    assert changed(img, empty) > 0.05             # the particles are what was drawn


def test_pixels_follow_the_drum_angle_orientation_and_speed(tablet_renderer):
    pos, q, v = bed()
    a = tablet_renderer.render(pos, q, v, 0.0, speed_range=(0, 0.2))
    assert changed(a, tablet_renderer.render(pos, q, v, 0.0, speed_range=(0, 0.2))) == 0.0   # deterministic
    assert changed(a, tablet_renderer.render(pos, q, v, 0.5, speed_range=(0, 0.2))) > 0.001  # marks turn
    q_turned = np.tile([np.cos(0.6), np.sin(0.6), 0.0, 0.0], (len(q), 1))
    assert changed(a, tablet_renderer.render(pos, q_turned, v, 0.0, speed_range=(0, 0.2))) > 0.01
    assert changed(a, tablet_renderer.render(pos, q, v[::-1], 0.0, speed_range=(0, 0.2))) > 0.01


def test_tablet_glyph_is_thinner_seen_edge_on_than_face_on():
    """The glyph is the true bi-convex shape: a single tablet at the centre seen along its
    axis covers more pixels than seen edge-on (a sphere would cover the same)."""
    geo = TabletGeometry(3.2e-3, 5.1e-3, 8e-3)
    r = DrumRenderer(DrumView.for_geometry(geo, 0.012, 0.01), (200, 200))
    pos = np.zeros((1, 3))
    face_on = np.array([[np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]])   # axis z -> -y (towards camera)
    edge_on = np.array([[1.0, 0.0, 0.0, 0.0]])                               # axis z stays vertical
    bg = r.render(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), 0.0)
    area = [np.sum(np.any(r.render(pos, o, [0.1], 0.0, speed_range=(0, 0.2)) != bg, axis=2))
            for o in (face_on, edge_on)]
    r.close()
    assert area[1] < 0.8 * area[0]
    sphere = DrumRenderer(DrumView.for_geometry(SphereGeometry(8e-3), 0.012, 0.01), (200, 200))
    s_area = [np.sum(np.any(sphere.render(pos, o, [0.1], 0.0, speed_range=(0, 0.2)) != bg, axis=2))
              for o in (face_on, edge_on)]
    sphere.close()
    assert abs(s_area[0] - s_area[1]) <= 0.02 * s_area[0]


def test_pancoat_render_writes_png_frames(finished_run, tmp_path):
    out = tmp_path / "frames"
    r = subprocess.run([sys.executable, "-m", "pancoat", "render", str(finished_run), "--frames", str(out),
                        "--every", "10", "--size", "160x120", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    files = sorted(out.glob("frame_*.png"))
    assert [f.name for f in files] == ["frame_00000.png", "frame_00001.png", "frame_00002.png",
                                       "frame_00003.png"]                    # frames 0, 10, 20, 30
    assert files[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert files[0].read_bytes() != files[-1].read_bytes()
    bad = subprocess.run([sys.executable, "-m", "pancoat", "render", str(finished_run), "--frames",
                          str(out), "--every", "0"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--every" in bad.stderr and "Traceback" not in bad.stderr


def test_rendering_releases_the_gil(tablet_renderer):
    """VTK draws without holding the GIL, so the simulation thread (and the GUI) keep
    running while a frame is drawn on the render thread."""
    import threading
    import time
    pos, q, v = bed(400, seed=1)
    ticks, stop = [0], threading.Event()

    def spin():
        while not stop.is_set():
            ticks[0] += 1
            time.sleep(0.0005)

    th = threading.Thread(target=spin)
    th.start()
    deadline = time.perf_counter() + 10.0
    while ticks[0] < 20 and time.perf_counter() < deadline:      # until the ticker is going
        time.sleep(0.001)
    assert ticks[0] >= 20, "the ticker thread never ran"
    t0, c0 = time.perf_counter(), ticks[0]
    n = 0
    while time.perf_counter() - t0 < 0.5 or n == 0:
        tablet_renderer.render(pos, q, v, 0.1 * n, speed_range=(0, 0.2))
        n += 1
    busy = (ticks[0] - c0) / (time.perf_counter() - t0)
    t1, c1 = time.perf_counter(), ticks[0]
    time.sleep(0.3)
    idle = (ticks[0] - c1) / (time.perf_counter() - t1)
    stop.set()
    th.join()
    assert busy > 0.3 * idle, f"{busy:.0f} ticks/s while rendering vs {idle:.0f} idle"
