# SPDX-License-Identifier: GPL-2.0-or-later
"""Writing a file so that nothing is lost or left behind: checked before the work, written under a
hidden part name beside the target, moved onto it only when complete.

A failure, a cancel or a signal removes the part file and leaves an existing target as it was. Only
a SIGKILL (or a power cut) can leave a part file: the next write into that folder removes those its
own pattern names once nothing has touched them for STALE_SECONDS (a writer touches its part file
every few seconds).
"""
import contextlib
import errno
import fcntl
import os
import re
import shutil
import sqlite3
import struct
import tempfile
import time

from .errors import InputError, OutputError

PART_SUFFIX = ".part"
STALE_SECONDS = 30 * 60
# tempfile.mkstemp's names: the prefix, 8 characters of its alphabet, the suffix.
_PART = re.compile(r"^\..+\.[a-z0-9_]{8}\.part(\.[A-Za-z0-9]+)?(-journal|-wal|-shm)?$")
_FS_IOC_GETFLAGS = 0x80086601
_IMMUTABLE, _APPEND_ONLY = 0x10, 0x20


def part_name(base):
    """(prefix, suffix) of the part files of the target file name `base`."""
    stem, extension = os.path.splitext(base)
    return "." + stem + ".", PART_SUFFIX + extension


def part_sibling(part, tag, extension):
    """The name of another part file beside the part file `part`, for what goes with it: `tag` before its
    token (unique while `part` is there), `extension` after; remove_stale_parts knows it too."""
    folder, base = os.path.split(part)
    head = base[:base.rindex(PART_SUFFIX)]  # ".stem.token"
    stem, token = head.rsplit(".", 1)
    return os.path.join(folder, f"{stem}.{tag}.{token}{PART_SUFFIX}{extension}")


def check_output_path(path, inputs=(), extensions=(".gpkg",)):
    """Raise InputError if `path` could not be written: call it before long work.

    inputs: files the run reads, which the output must not be; extensions: the endings allowed."""
    target = os.path.abspath(os.fspath(path))
    folder, base = os.path.split(target)
    if os.path.isdir(target):
        raise InputError(f"{target} is a folder: expected the path of a {extensions[0]} file")
    if not base.lower().endswith(extensions):
        raise InputError(f"{base}: expected a file name ending in {' or '.join(extensions)}")
    if not os.path.isdir(folder):
        above = folder
        while above and not os.path.exists(above):
            above = os.path.dirname(above) if os.path.dirname(above) != above else ""
        if above and not os.path.isdir(above):
            raise InputError(f"{above} is a file, not a folder: choose an output in a folder")
        raise InputError(f"the folder {folder} does not exist: create it or choose another")
    for source in inputs:
        if source and _same_file(target, os.fspath(source)):
            raise InputError(f"{target} is the input {source}: writing it would destroy what is being read; "
                             "choose another output file")
    if not os.access(folder, os.W_OK):
        raise InputError(f"cannot write in the folder {folder}: choose another folder")
    # os.access() says yes to root everywhere, /proc and /sys included: create a file to be sure,
    # named as the part file will be (a name that is too long fails here, not after the work).
    prefix, suffix = part_name(base)
    try:
        fd, probe = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            raise InputError(f"the file name {base} is too long ({len(base)} characters): the part file written "
                             f"beside it needs {len(prefix) + 8 + len(suffix)}, more than the folder allows; "
                             "choose a shorter name") from None
        raise InputError(f"cannot write in the folder {folder} ({e.strerror}): choose another folder") from None
    os.close(fd)
    _remove_quietly(probe)
    if os.path.lexists(target):
        _check_replaceable(target)


@contextlib.contextmanager
def written_atomically(target, log=lambda message: None):
    """`with written_atomically(target) as part:` write the file `part`; on a normal exit it replaces
    `target`, on any exception it is removed (with the journals SQLite may have left)."""
    target = os.path.abspath(os.fspath(target))
    folder, base = os.path.split(target)
    remove_stale_parts(folder, log)
    prefix, suffix = part_name(base)
    try:
        fd, part = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    except OSError as e:
        raise _output_error(e, folder, target) from None
    os.close(fd)
    try:
        os.remove(part)  # the writer creates the file itself; the name stays ours in this folder
        if os.path.exists(target):
            log(f"overwriting {target}")
        try:
            yield part
        except OutputError:
            raise
        except (OSError, sqlite3.Error) as e:
            raise _output_error(e, folder, target) from None
        try:
            os.replace(part, target)
        except PermissionError as e:
            raise InputError(f"cannot replace {target} ({e.strerror}): it may be open in another program; "
                             "close it there or choose another file name") from None
    except BaseException:
        for name in (part, part + "-journal", part + "-wal", part + "-shm"):
            _remove_quietly(name)
        raise


def remove_stale_parts(folder, log=lambda message: None, now=None):
    """Remove the part files of killed runs in `folder`: our pattern, untouched for STALE_SECONDS."""
    now = time.time() if now is None else now
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if not _PART.match(name):
            continue
        path = os.path.join(folder, name)
        try:
            if os.path.isfile(path) and now - os.stat(path).st_mtime > STALE_SECONDS:
                os.remove(path)
                log(f"removed {path}, left by a run that was killed")
        except OSError:
            pass


def disk_full(error, folder):
    """Whether `error` (raised while writing into `folder`) means the disk is full."""
    text = str(error).lower()
    if getattr(error, "errno", None) == errno.ENOSPC or "disk is full" in text or "no space left" in text:
        return True
    try:
        return shutil.disk_usage(folder).free < 1 << 20
    except OSError:
        return False


def _output_error(error, folder, target):
    if disk_full(error, folder):
        return OutputError(f"the disk is full at {folder}: free some space or choose another folder "
                           f"({os.path.basename(target)} was not written; an existing one is kept)")
    if isinstance(error, OSError):
        reason = error.strerror or str(error)
        return OutputError(f"cannot write {target} ({reason}): choose another folder")
    return error


def _same_file(a, b):
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b)
    except OSError:
        return False


def _check_replaceable(target):
    """An immutable or append-only target (chattr +i, +a) cannot be replaced, even by root."""
    flags = 0
    try:
        with open(target, "rb") as f:
            flags = struct.unpack("l", fcntl.ioctl(f.fileno(), _FS_IOC_GETFLAGS, struct.pack("l", 0)))[0]
    except OSError:
        pass  # not a file system that has them
    if flags & (_IMMUTABLE | _APPEND_ONLY):
        mark = "immutable" if flags & _IMMUTABLE else "append-only"
        raise InputError(f"cannot replace {target}: it is marked {mark} (chattr); remove the mark "
                         "(chattr -i, -a) or choose another file name")


def _remove_quietly(path):
    try:
        os.remove(path)
    except OSError:
        pass
