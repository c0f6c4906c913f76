# SPDX-License-Identifier: GPL-2.0-or-later
"""Tiles on a dask.distributed cluster: the same tasks and results as pool.run_tasks, each tile's
task reading its own window, the cancel shared through a Dask Event."""
import ctypes
import os
import time
import uuid

from ..errors import Cancelled, InputError

_POLL = 0.1  # seconds between looks at the tiles and at the caller's cancel
_REMOTE_ASK = 0.5  # seconds between a cluster worker's looks at the cancel flag (a scheduler round trip)


def on_cluster(fn, tasks, address, is_cancelled, on_result):
    try:
        import distributed
    except ImportError:
        raise InputError("scheduler: running on a Dask cluster needs dask.distributed (Debian: "
                         "apt install python3-distributed; elsewhere: pip install distributed)") from None
    try:
        client = distributed.Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError) as e:
        raise InputError(f"scheduler: cannot reach the Dask scheduler at {address} ({e}): expected the "
                         "address of a running dask.distributed scheduler, e.g. tcp://host:8786") from None
    name = f"aht-cancel-{uuid.uuid4().hex}"
    stop = distributed.Event(name, client=client)
    try:
        futures = [client.submit(_on_dask_worker, fn, task, name, key=f"aht-tile-{task.index}-{name}", pure=False)
                   for task in tasks]
        pending = set(futures)
        try:
            while pending:
                for future in [f for f in pending if f.done()]:
                    pending.discard(future)
                    on_result(future.result())  # raises a worker's exception here
                    future.release()
                if is_cancelled():
                    raise Cancelled()
                if pending:
                    time.sleep(_POLL)
        except BaseException:
            stop.set()
            client.cancel(list(pending))
            raise
    finally:
        client.close()


def _on_dask_worker(fn, task, name):
    import distributed

    _adaptive_malloc()
    stop = distributed.Event(name)
    last = [0.0, False]

    def is_cancelled():
        now = time.monotonic()
        if now - last[0] > _REMOTE_ASK:
            last[:] = [now, stop.is_set()]
        return last[1]
    return fn(task, is_cancelled)


# glibc's mallopt() parameters (malloc.h), and the largest mmap threshold its adaptive rule reaches
# on 64-bit systems (DEFAULT_MMAP_THRESHOLD_MAX), with the trim threshold it then sets, twice that.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_MAX = 32 << 20
_malloc_set = False


def _adaptive_malloc():
    """Undo, in this process, what Dask's nanny does to glibc's malloc: it starts its workers with
    MALLOC_TRIM_THRESHOLD_=65536, and any such setting also turns glibc's adaptive mmap threshold
    off, so every numpy temporary over 128 KiB is mapped afresh and its pages faulted in: the engine
    then takes 1.4 times the CPU on a tile (measured). The thresholds are set where glibc's own rule
    would take them, once per process; elsewhere than glibc, nothing is done."""
    global _malloc_set
    if _malloc_set or not any(name in os.environ for name in (
            "MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_MAX_")):
        return
    _malloc_set = True
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)
        libc.mallopt(_M_TRIM_THRESHOLD, 2 * _MMAP_THRESHOLD_MAX)
    except (OSError, AttributeError):  # not glibc
        pass
