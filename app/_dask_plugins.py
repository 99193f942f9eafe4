"""Dask plugins of ``pancoat sweep`` (imported only by the sweep, never by ``pancoat run``)."""
from __future__ import annotations

import signal
import threading

from distributed import WorkerPlugin


class IgnoreInterrupt(WorkerPlugin):
    """Local workers leave Ctrl-C to the sweep.

    A terminal's Ctrl-C reaches every process of its group, the local workers too; the
    sweep (the client) then asks the running cases to close their files and closes the
    cluster itself.  Registered only on the LocalCluster the sweep owns (a worker the
    nanny restarts gets it too), never on a cluster given with ``--scheduler``.
    """

    name = "pancoat-ignore-sigint"

    def setup(self, worker):
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
