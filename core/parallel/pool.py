# SPDX-License-Identifier: GPL-2.0-or-later
"""Where the tiles run: in this process, in worker processes, or on a Dask cluster (cluster.py).

Tiles are independent once their seams are fixed, so every way gives the same
results; each result comes back to the caller (on_result) as its tile ends. A cancel
or a failed tile stops the others: the workers ask a shared flag as the engine asks
is_cancelled, and what is still queued is dropped. The writer's workers, which bind the
GeoPackage's rows (geopackage/parts.py), run here too, with their results in order (ordered_results).
"""
import collections
import concurrent.futures
import contextlib
import itertools
import multiprocessing
import os
import signal
import sys
import sysconfig
import threading
import time

from ..errors import Cancelled, InputError

_POLL = 0.1  # seconds between looks at the tiles and at the caller's cancel
_PARENT_POLL = 0.5  # seconds between a worker's looks at whether its caller is still there


def run_tasks(fn, tasks, *, workers=1, scheduler=None, is_cancelled=None, on_result=None):
    """fn(task, is_cancelled) for every task; on_result(result) here, as each ends (in any order).

    workers: processes on this machine (1: in this process; 0: one per core); scheduler: the
    address of a dask.distributed scheduler (then workers is ignored)."""
    is_cancelled = is_cancelled or (lambda: False)
    on_result = on_result or (lambda result: None)
    if scheduler:
        from .cluster import on_cluster  # Dask is imported only for a cluster run
        return on_cluster(fn, tasks, scheduler, is_cancelled, on_result)
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(tasks) <= 1:
        for task in tasks:
            if is_cancelled():
                raise Cancelled()
            on_result(fn(task, is_cancelled))
        return
    _in_processes(fn, tasks, min(workers, len(tasks)), is_cancelled, on_result)


def check_workers(workers):
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise InputError(f"workers: expected 0 (one per core) or a whole number of processes, got {workers!r}")
    return workers


# -- processes on this machine ---------------------------------------------------------------

_stop = None  # in a worker process: the shared cancel flag


def _start_worker(stop, parent):
    global _stop
    _stop = stop
    # Ctrl-C reaches the whole process group: the caller answers it and sets the flag.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with, args=(parent,), daemon=True, name="aht-parent-watch").start()


def _exit_with(parent):
    """A worker whose caller is gone (killed: no cancel can reach it) ends too, within a second,
    instead of working on for nobody under pid 1."""
    while os.getppid() == parent:
        time.sleep(_PARENT_POLL)
    os._exit(1)


def _in_worker(fn, task):
    return fn(task, _stop.is_set)


_shared = None  # (pool, stop) while a shared_pool() block runs


@contextlib.contextmanager
def shared_pool(workers):
    """Within the block, the runs in processes here (run_tasks, ordered_results) share the same
    `workers` processes (0: one per core), started once: a tiled run's tiles, then its writer's parts.
    Each process then counts once in the memory of the run, not once per stage (Borneo, 2 workers:
    the peaks summed over the processes, 1.35-1.6 -> 1.16 GB)."""
    global _shared
    workers = workers or os.cpu_count() or 1
    if workers == 1 or _shared is not None:
        yield
        return
    with _process_pool(workers) as shared:
        _shared = shared
        try:
            yield
        finally:
            _shared = None


@contextlib.contextmanager
def _process_pool(workers):
    """(pool, stop): `workers` processes and the flag that tells their tasks to stop, set on the way
    out of the block by an exception (a cancel, a failed task, a closed generator). Inside a
    shared_pool() block, its processes, whatever `workers` is."""
    if _shared is not None:  # a failure here ends the run: the shared pool stops with it
        with _stopped_on_failure(*_shared):
            yield _shared
        return
    # Fresh interpreters (spawn), not forks of this process: a fork would inherit the caller's
    # memory (QGIS's included) and its threads.
    context = multiprocessing.get_context("spawn")
    context.set_executable(python_executable())
    stop = context.Event()
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker,
                                                initargs=(stop, os.getpid())) as pool:
        with _stopped_on_failure(pool, stop):
            yield pool, stop


@contextlib.contextmanager
def _stopped_on_failure(pool, stop):
    """On an exception out of the block: the tasks told to stop, the queued ones dropped."""
    try:
        yield
    except BaseException:
        stop.set()
        # cancel_futures, not each future's cancel(): Python 3.11's pool can miss the last wake-up
        # after futures cancelled one by one, and its shutdown then waits for ever.
        pool.shutdown(wait=True, cancel_futures=True)
        raise


def _in_processes(fn, tasks, workers, is_cancelled, on_result):
    with _process_pool(workers) as (pool, _):
        pending = {pool.submit(_in_worker, fn, task) for task in tasks}
        while pending:
            done, pending = concurrent.futures.wait(pending, timeout=_POLL,
                                                    return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                on_result(future.result())
            if is_cancelled():
                raise Cancelled()


def ordered_results(fn, tasks, workers, is_cancelled=None, ahead=2):
    """fn(task, is_cancelled) for each task of the iterable `tasks`, in `workers` processes; yields
    the results in the tasks' order. Tasks are drawn at most `ahead` per worker ahead of the results,
    so that a lazy iterable's tasks are made (and held) only a few at a time."""
    is_cancelled = is_cancelled or (lambda: False)
    tasks = iter(tasks)
    with _process_pool(workers) as (pool, _):
        queued = collections.deque()
        while True:
            for task in itertools.islice(tasks, ahead * workers - len(queued)):
                queued.append(pool.submit(_in_worker, fn, task))
            if not queued:
                return
            future = queued.popleft()
            while True:
                try:
                    result = future.result(timeout=_POLL)
                    break
                except concurrent.futures.TimeoutError:
                    if is_cancelled():
                        raise Cancelled() from None
            try:
                yield result
            except GeneratorExit:
                if not queued:  # closed with nothing queued (after its last result): a shared pool goes on
                    return
                raise


def python_executable():
    """The Python that runs worker processes: this one, also inside QGIS, whose sys.executable is
    QGIS itself and whose sys.exec_prefix may come from another Python on the PATH: the one is
    found from where the running interpreter was built and where its standard library is."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    home = os.path.dirname(os.path.dirname(os.__file__))  # .../lib/python3.11 -> .../lib, or Python39\Lib
    executable = os.path.realpath(sys.executable) if sys.executable else ""
    mine = executable.startswith(os.path.realpath(os.path.dirname(home)) + os.sep) or sys.prefix != sys.base_prefix
    if mine and os.path.basename(executable).lower().startswith("python"):  # a venv's python, too
        return sys.executable
    folders = [sysconfig.get_config_var("BINDIR") or "", os.path.join(os.path.dirname(home), "bin"), home]
    for folder in folders:
        for candidate in (f"python{version}", "python3", "python.exe", "python3.exe"):
            path = os.path.join(folder, candidate)
            if folder and os.path.isfile(path):
                return path
    raise InputError(f"workers: no Python {version} interpreter found in {', '.join(filter(None, folders))} to "
                     "start worker processes: use one worker (WORKERS=1, --workers 1)")
