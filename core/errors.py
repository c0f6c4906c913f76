# SPDX-License-Identifier: GPL-2.0-or-later
"""Errors the core raises on purpose; anything else is a bug."""


class InputError(ValueError):
    """The input cannot be triangulated as given; the message says why and what to do."""


class Cancelled(Exception):
    """The caller's is_cancelled() answered True; nothing was written."""


class OutputError(OSError):
    """The output cannot be written (a full disk, a vanished folder); the message says why and what
    to do. Nothing was written and an existing file was kept."""
