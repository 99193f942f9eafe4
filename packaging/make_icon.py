"""Draw the pancoat icon: bi-convex tablets in a turning drum.

Writes ``resources/icons/pancoat.svg`` and ``resources/icons/pancoat.png`` (256 px)
from one list of shapes, so the two agree.  The tablets are the exact bi-convex
silhouette (a band of edge thickness ``b`` capped by two circular arcs up to the centre
thickness ``t``), not ellipses.  The PNG is rasterised here with numpy (4x4
supersampling) and written with zlib, so no imaging library is needed::

    python packaging/make_icon.py
"""
from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import numpy as np

SIZE = 256
DRUM = (128.0, 128.0, 112.0)          # centre x, y, inner radius [px]
RIM = 10.0                            # drum wall width [px]
SURFACE_DEG = 28.0                    # bed surface tilt (the dynamic angle of repose)
SURFACE_OFFSET = 8.0                  # surface line below the drum centre [px]
COLOURS = {"background": None, "drum": "#203040", "rim": "#8fa8c0", "bed": "#35577a",
           "tablet": "#f2efe6", "tablet_edge": "#1b2733"}
# tablets: centre x, y [px], width w, centre thickness t, edge thickness b, angle [deg]
TABLETS = [
    (84, 150, 62, 26, 12, -28), (150, 132, 62, 26, 12, -20), (112, 196, 62, 26, 12, 10),
    (178, 178, 62, 26, 12, 40), (60, 196, 52, 22, 10, 70), (196, 104, 52, 22, 10, -30),
]
OUTLINE = 4.0


def _cap_radius(w, t, b):
    s = (t - b) / 2.0                   # sagitta of a cap over the half-width w/2
    return ((w / 2.0) ** 2 + s * s) / (2.0 * s)


def _surface_line():
    """A point and unit normal (pointing into the bed) of the bed surface."""
    cx, cy, _ = DRUM
    a = math.radians(SURFACE_DEG)
    direction = (math.cos(a), -math.sin(a))          # screen y points down
    normal = (math.sin(a), math.cos(a))              # downwards, into the bed
    return (cx, cy + SURFACE_OFFSET), direction, normal


def svg() -> str:
    cx, cy, r = DRUM
    (px, py), (dx, dy), _ = _surface_line()
    # chord ends: the surface line meets the drum wall
    fx, fy = px - cx, py - cy
    bq = fx * dx + fy * dy
    disc = math.sqrt(bq * bq - (fx * fx + fy * fy - r * r))
    (x0, y0), (x1, y1) = [(px + s * dx, py + s * dy) for s in (-bq - disc, -bq + disc)]
    large = 1 if SURFACE_OFFSET < 0 else 0      # the bed holds the centre: the longer arc
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{SIZE}" height="{SIZE}" '
           f'viewBox="0 0 {SIZE} {SIZE}">',
           f'  <circle cx="{cx:g}" cy="{cy:g}" r="{r + RIM / 2:g}" fill="{COLOURS["drum"]}" '
           f'stroke="{COLOURS["rim"]}" stroke-width="{RIM:g}"/>',
           f'  <path d="M {x0:.2f} {y0:.2f} L {x1:.2f} {y1:.2f} A {r:g} {r:g} 0 {large} 1 {x0:.2f} {y0:.2f} Z" '
           f'fill="{COLOURS["bed"]}"/>']
    for (x, y, w, t, b, ang) in TABLETS:
        rc = _cap_radius(w, t, b)
        d = (f"M {-w / 2:g} {-b / 2:g} A {rc:.3f} {rc:.3f} 0 0 1 {w / 2:g} {-b / 2:g} "
             f"L {w / 2:g} {b / 2:g} A {rc:.3f} {rc:.3f} 0 0 1 {-w / 2:g} {b / 2:g} Z")
        out.append(f'  <path transform="translate({x:g} {y:g}) rotate({ang:g})" d="{d}" '
                   f'fill="{COLOURS["tablet"]}" stroke="{COLOURS["tablet_edge"]}" stroke-width="{OUTLINE:g}"/>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _rgb(hex_colour):
    return np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)], float)


def _inside_tablet(x, y, w, t, b, half_extra=0.0):
    """Pixels inside the bi-convex silhouette grown by ``half_extra`` [px]."""
    rc = _cap_radius(w, t, b)
    off = t / 2.0 - rc                 # the upper cap's centre is at v = off (and -off)
    inside = np.abs(x) <= w / 2.0 + half_extra
    inside &= np.hypot(x, y - off) <= rc + half_extra
    inside &= np.hypot(x, y + off) <= rc + half_extra
    return inside


def png_pixels(ss: int = 4) -> np.ndarray:
    """RGBA image (SIZE, SIZE, 4) uint8, supersampled ss x ss per pixel."""
    n = SIZE * ss
    coords = (np.arange(n) + 0.5) / ss
    X, Y = np.meshgrid(coords, coords)
    cx, cy, r = DRUM
    rgb = np.zeros((n, n, 3))
    alpha = np.zeros((n, n))
    dist = np.hypot(X - cx, Y - cy)
    rim = dist <= r + RIM
    rgb[rim] = _rgb(COLOURS["rim"])
    alpha[rim] = 1.0
    inner = dist <= r
    rgb[inner] = _rgb(COLOURS["drum"])
    (px, py), _, (nx, ny) = _surface_line()
    bed = inner & ((X - px) * nx + (Y - py) * ny >= 0)
    rgb[bed] = _rgb(COLOURS["bed"])
    for (x, y, w, t, b, ang) in TABLETS:
        a = math.radians(ang)
        u = (X - x) * math.cos(a) + (Y - y) * math.sin(a)
        v = -(X - x) * math.sin(a) + (Y - y) * math.cos(a)
        edge = _inside_tablet(u, v, w, t, b, OUTLINE / 2)
        rgb[edge] = _rgb(COLOURS["tablet_edge"])
        body = _inside_tablet(u, v, w, t, b, -OUTLINE / 2)
        rgb[body] = _rgb(COLOURS["tablet"])
    rgba = np.concatenate([rgb * alpha[..., None], 255.0 * alpha[..., None]], axis=2)
    rgba = rgba.reshape(SIZE, ss, SIZE, ss, 4).mean(axis=(1, 3))
    # un-premultiply the colour where the edge is partly transparent
    a = rgba[..., 3:4] / 255.0
    rgba[..., :3] = np.where(a > 0, rgba[..., :3] / np.maximum(a, 1e-9), 0.0)
    return np.clip(np.rint(rgba), 0, 255).astype(np.uint8)


def write_png(path, pixels: np.ndarray) -> None:
    h, w, _ = pixels.shape
    raw = b"".join(b"\x00" + pixels[i].tobytes() for i in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))
    Path(path).write_bytes(png)


def main() -> None:
    out = Path(__file__).resolve().parent.parent / "resources" / "icons"
    out.mkdir(parents=True, exist_ok=True)
    (out / "pancoat.svg").write_text(svg(), encoding="utf-8")
    write_png(out / "pancoat.png", png_pixels())
    print(f"wrote {out / 'pancoat.svg'} and {out / 'pancoat.png'}")


if __name__ == "__main__":
    main()
