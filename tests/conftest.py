# SPDX-License-Identifier: GPL-2.0-or-later
"""Hypothesis profiles: "ci" (the default: fixed seed, a few hundred examples, a couple of minutes)
and "long" (`make test-long`: thousands); the engine's path."""
import os

from hypothesis import HealthCheck, settings

# The engine's compiled kernels (where numba is installed) on every DEM, even the small ones a run
# leaves to numpy (core/engine/compiled.py); `make test` runs the engine's tests again with AHT_NUMBA=0.
os.environ.setdefault("AHT_NUMBA", "1")

settings.register_profile("ci", max_examples=300, derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("long", max_examples=5000, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile("ci")


def pytest_addoption(parser):
    parser.addoption("--golden-print", action="store_true",
                     help="print the golden digests of tests/core/test_golden.py as they come out")
