# SPDX-License-Identifier: GPL-2.0-or-later
"""The run's private directories a run makes beside its output (safe_output.RunDirectory), for the
tests that kill a run mid-write, and the attacks on them (tests/core/test_part_files.py)."""
import json
import os
import time

import pytest

RUN_PREFIX = ".aht-run-"  # core.safe_output.RUN_PREFIX, spelled out: the plugin's tests do not import the core
MARKER = "aht-run"


def part_files(folder):
    """The run directories in `folder` (sorted names): what a run leaves only when it is killed."""
    return sorted(name for name in os.listdir(folder) if name.startswith(RUN_PREFIX) and len(name) == 17
                  and os.path.isdir(os.path.join(folder, name)) and not os.path.islink(os.path.join(folder, name)))


def run_marker(folder, name):
    """The marker of the run directory `name` in `folder`: pid, start, boot, host."""
    with open(os.path.join(folder, name, MARKER), encoding="ascii") as f:
        return json.load(f)


def wait_for_part_file(process, folder, timeout=300, extension=".gpkg"):
    """Until the output's part file (a file ending in `extension` in a run directory) appears."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        for name in part_files(folder):
            try:
                inside = os.listdir(os.path.join(folder, name))
            except OSError:
                continue
            if any(entry.endswith(extension) for entry in inside):
                time.sleep(0.5)  # well into the write
                return
        if process.poll() is not None:
            pytest.fail(f"the run ended before writing: {process.communicate()}")
        time.sleep(0.05)
    pytest.fail("no part file appeared")


def look_alikes(folder, age=3600 * 24 * 30):
    """The user's files whose names look like part files (those the old clean-up deleted), with old
    times: {name: content}. No run may remove or change them."""
    names = {".notes.20240101.part.txt": "notes", ".thesis.draft_v2.part": "thesis", ".report.final_v3.part.pdf": "pdf",
             ".out.abcd1234.part.gpkg": "a part-like gpkg", ".out.abcd1234.part.gpkg-journal": "journal",
             ".aht-run-": "a file, not a run's directory", ".aht-run-abcd1234.txt": "a file"}
    then = time.time() - age
    for name, text in names.items():
        path = os.path.join(folder, name)
        with open(path, "w") as f:
            f.write(text)
        os.utime(path, (then, then))
    return names


def check_look_alikes(folder, names):
    for name, text in names.items():
        path = os.path.join(folder, name)
        assert os.path.isfile(path), f"{name} was removed"
        with open(path) as f:
            assert f.read() == text, f"{name} was changed"
