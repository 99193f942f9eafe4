"""What the ``pancoat`` subcommands share on the terminal: the exit codes, the progress
line, the Ctrl-C/SIGTERM handling of a run, and loading the scene a command names.

Exit status (an interface): 0 done; 2 bad input (scene, options); 3 numerical failure
detected at run time (frames before it are kept); 130 interrupted (Ctrl-C, SIGTERM;
the file stays readable with complete = false).

Imports nothing beyond the standard library at module level, so a Dask worker that
imports :mod:`pancoat.sweep` pays nothing for it.
"""
from __future__ import annotations

import signal
import sys
import time

EXIT_OK, EXIT_INPUT, EXIT_NUMERICAL, EXIT_INTERRUPTED = 0, 2, 3, 130


def fmt_eta(s: float) -> str:
    """Seconds as ``mm:ss`` or ``h:mm:ss``; ``--:--`` when unknown (nan or inf)."""
    if s != s or s == float("inf"):
        return "--:--"
    s = int(s + 0.5)
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class StatusLine:
    """One self-rewriting status line (stderr by default): rewritten in place at most
    every ``tty_every`` s on a terminal, else a new line every ``log_every`` s (a log
    file or CI gets a readable trail, not a torrent)."""

    def __init__(self, quiet: bool, stream=None, tty_every: float = 0.25, log_every: float = 5.0):
        self.quiet, self.last = quiet, 0.0
        self.stream = sys.stderr if stream is None else stream
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every = tty_every if self.tty else log_every

    def due(self, force: bool = False) -> bool:
        """Whether a line is to be shown now (and, if so, the clock restarts)."""
        if self.quiet:
            return False
        now = time.monotonic()
        if not force and now - self.last < self.every:
            return False
        self.last = now
        return True

    def show(self, line: str, pad: str = "") -> None:
        self.stream.write(("\r" + line + pad) if self.tty else (line + "\n"))
        self.stream.flush()

    def finish(self) -> None:
        if not self.quiet and self.tty:
            self.stream.write("\n")
            self.stream.flush()


class ProgressBar(StatusLine):
    """The run's status line: simulated time, steps/s, ETA."""

    def update(self, p, force=False):
        if not self.due(force):
            return
        width = 24
        done = int(width * p.fraction)
        bar = "#" * done + "-" * (width - done)
        self.show(f"t = {p.time:8.4f} / {p.duration:g} s [{bar}] {100 * p.fraction:5.1f}%  "
                  f"{p.steps_per_second:9.0f} steps/s  ETA {fmt_eta(p.eta_seconds)}")


class StopRequest:
    """Ctrl-C / SIGTERM during a run: the handler only notes the request, and the run
    stops at the next chunk boundary (<= 0.2 s), where no HDF5 call is in flight, so
    the interrupt can neither land inside h5py (which may swallow it) nor corrupt the
    file.  A second signal stops at once."""

    def __init__(self):
        self.signum = None

    def __call__(self, signum, frame):
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def requested(self) -> bool:
        return self.signum is not None

    def install(self):
        self.previous = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def restore(self):
        for s, h in self.previous.items():
            signal.signal(s, h)


def load_scene_args(args):
    """The scene of ``args.scene`` with the ``--set`` overrides; raises SceneError."""
    from pancoat.core.scene import load_scene
    return load_scene(args.scene, overrides=args.set or ())
