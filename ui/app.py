"""``pancoat gui``: the application object, the window, and the headless screenshot mode."""
from __future__ import annotations

import os
import sys
import time


def main(path=None, run_for=None, screenshot=None, output=None) -> int:
    """Open the window on ``path`` (scene .toml or run .h5).

    With ``run_for`` seconds (wall clock), start the run, wait that long, save a
    screenshot of the whole window to ``screenshot`` (if given) and exit; this works
    with QT_QPA_PLATFORM=offscreen.  Exit status: 0, or 2 when the file or the scene
    is invalid (the reason is printed), 3 when the run failed numerically.
    """
    from PySide6.QtCore import QTimer, qInstallMessageHandler
    from PySide6.QtWidgets import QApplication

    from pancoat.ui.main_window import MainWindow

    def qt_messages(kind, context, message):
        # the offscreen platform's notice that it has no window manager is not news
        if "propagateSizeHints" not in message:
            print(f"qt: {message}", file=sys.stderr)

    qInstallMessageHandler(qt_messages)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("pancoat")
    win = MainWindow(output=output)
    headless = run_for is not None or screenshot is not None
    win.headless_exit = headless
    if path is not None:
        if not os.path.exists(path):
            print(f"pancoat gui: {path}: no such file", file=sys.stderr)
            win.shutdown()
            return 2
        if not win.open_path(path) and headless:
            print(f"pancoat gui: {win.last_error.splitlines()[0]}", file=sys.stderr)
            win.shutdown()
            return 2
    win.show()
    if not headless:
        return app.exec()
    if win.form.scene is None and win.replay is None:
        print(f"pancoat gui: {win.form.error}", file=sys.stderr)
        win.shutdown()
        return 2
    result = {"code": 0}
    if win.replay is None and run_for:
        win.start_run()
    t_end = time.monotonic() + (run_for or 0.0)

    def finish():
        # wait for the requested time and for a frame drawn at the view's size (up to 20 s more)
        if (time.monotonic() < t_end or not win.view.fits) and time.monotonic() < t_end + 20:
            QTimer.singleShot(100, finish)
            return
        if screenshot:
            os.makedirs(os.path.dirname(os.path.abspath(screenshot)), exist_ok=True)
            win.grab().save(screenshot, "PNG")
            print(f"pancoat gui: screenshot {screenshot}", file=sys.stderr)
        if win.last_error:
            print(f"pancoat gui: {win.last_error}", file=sys.stderr)
            result["code"] = 3
        win.close()
        app.quit()

    QTimer.singleShot(100, finish)
    app.exec()
    return result["code"]
