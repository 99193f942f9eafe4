"""The ``pancoat gui`` and ``pancoat render`` commands: wiring only.

Qt, pyqtgraph and VTK are imported inside these functions, never at import time, so
that ``pancoat run`` stays headless.
"""
from __future__ import annotations

import os
import sys

from pancoat.console import EXIT_INPUT, EXIT_OK

_MISSING = ("pancoat {cmd}: the GUI libraries are not installed ({err}); install them with "
            "`pip install 'pancoat[gui]'` (make setup does)")


def cmd_gui(args) -> int:
    try:
        from pancoat.ui.app import main as gui_main
    except ImportError as e:
        print(_MISSING.format(cmd="gui", err=e), file=sys.stderr)
        return EXIT_INPUT
    return gui_main(args.file, run_for=args.run_for, screenshot=args.screenshot, output=args.output)


def cmd_render(args) -> int:
    if not os.path.exists(args.run):
        print(f"pancoat render: {args.run}: no such file", file=sys.stderr)
        return EXIT_INPUT
    if args.every < 1:
        print(f"pancoat render: --every = {args.every}: must be an integer >= 1", file=sys.stderr)
        return EXIT_INPUT
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
        if w < 16 or h < 16:
            raise ValueError
    except ValueError:
        print(f"pancoat render: --size = {args.size}: must be WIDTHxHEIGHT, each >= 16 pixels",
              file=sys.stderr)
        return EXIT_INPUT
    try:
        from pancoat.ui.render import render_run
    except ImportError as e:
        print(_MISSING.format(cmd="render", err=e), file=sys.stderr)
        return EXIT_INPUT
    from pancoat.core.scene import SceneError

    def progress(k, n):
        if not args.quiet and (k == n or k % 10 == 0):
            print(f"\rpancoat render: {k}/{n} frames", end="" if k < n else "\n", file=sys.stderr)

    try:
        paths = render_run(args.run, args.frames, every=args.every, size=(w, h), progress=progress)
    except (OSError, KeyError) as e:
        print(f"pancoat render: {args.run} is not a pancoat run file ({e})", file=sys.stderr)
        return EXIT_INPUT
    except SceneError as e:
        print(f"pancoat render: the scene stored in {args.run} is invalid: {e}", file=sys.stderr)
        return EXIT_INPUT
    if not args.quiet:
        print(f"pancoat render: wrote {len(paths)} frames to {args.frames}", file=sys.stderr)
    return EXIT_OK


def add_parsers(sub) -> None:
    g = sub.add_parser("gui", help="open the desktop GUI on a scene or a finished run")
    g.add_argument("file", nargs="?", help="scene (.toml) or run (.h5) to open")
    g.add_argument("--run-for", type=float, metavar="SECONDS",
                   help="start the run, wait this long (wall clock), then exit (with --screenshot)")
    g.add_argument("--screenshot", metavar="OUT.png", help="save a screenshot of the window before exiting")
    g.add_argument("-o", "--output", metavar="OUT.h5", help="where the run is written (default out/gui/NAME.h5)")
    g.set_defaults(func=cmd_gui)
    r = sub.add_parser("render", help="render a run's frames as PNG images (headless, VTK)")
    r.add_argument("run", help="run file (.h5)")
    r.add_argument("--frames", required=True, metavar="DIR", help="directory for frame_00000.png ...")
    r.add_argument("--every", type=int, default=1, metavar="K", help="render every K-th frame")
    r.add_argument("--size", default="960x720", help="image size WIDTHxHEIGHT in pixels")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_render)
