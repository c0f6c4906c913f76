# SPDX-License-Identifier: GPL-2.0-or-later
"""SIGTERM cancels a run as Ctrl-C does, so that a killed qgis_process leaves nothing behind.

qgis_process 3.22 turns SIGINT into a cancel but lets SIGTERM end the process at once, with the
run's temporary files still on disk. A Python handler can only be set in the main thread, which is
where qgis_process runs algorithms; QGIS desktop runs them in tasks, and has its own way to cancel.

The first SIGTERM asks the run to stop (the feedback's cancel, which the run asks for often); one
that comes after it stops the run at once, wherever it waits, as a second Ctrl-C does on the
command line: Cancelled is raised in the main thread, and the run's clean-up still runs.
"""
import signal
import threading

from .core import Cancelled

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

    def cancel(signum, frame):
        if feedback.isCanceled():  # asked already, and the run is still there: stop it now
            raise Cancelled()
        feedback.cancel()
    _previous = signal.signal(signal.SIGTERM, cancel)
