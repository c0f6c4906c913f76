# SPDX-License-Identifier: GPL-2.0-or-later
"""SIGTERM cancels a run as Ctrl-C does, so that a killed qgis_process leaves nothing behind.

qgis_process 3.22 turns SIGINT into a cancel but lets SIGTERM end the process at once, with the
GeoPackage's part file still on disk. A Python handler can only be set in the main thread, which is
where qgis_process runs algorithms; QGIS desktop runs them in tasks, and has its own way to cancel.
"""
import signal
import threading

_previous = None


def stop_on_sigterm(feedback):
    """While a run goes on, SIGTERM cancels `feedback`; None puts the previous handler back."""
    global _previous
    if threading.current_thread() is not threading.main_thread():
        return
    if feedback is None:
        if _previous is not None:
            signal.signal(signal.SIGTERM, _previous)
            _previous = None
        return
    _previous = signal.signal(signal.SIGTERM, lambda signum, frame: feedback.cancel())
