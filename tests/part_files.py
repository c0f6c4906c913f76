# SPDX-License-Identifier: GPL-2.0-or-later
"""The hidden part files a run writes beside its output, for the tests that kill a run mid-write."""
import os
import time

import pytest


def part_files(folder):
    return [name for name in os.listdir(folder) if ".part." in name]


def wait_for_part_file(process, folder, timeout=300):
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if part_files(folder):
            time.sleep(0.5)  # well into the write
            return
        if process.poll() is not None:
            pytest.fail(f"the run ended before writing: {process.communicate()}")
        time.sleep(0.05)
    pytest.fail("no part file appeared")
