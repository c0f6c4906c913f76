# SPDX-License-Identifier: GPL-2.0-or-later
"""Hypothesis profiles: "ci" (the default: fixed seed, a few hundred examples, a couple of minutes)
and "long" (`make test-long`: thousands); numba's cache."""
import os

from hypothesis import HealthCheck, settings

# numba's compiled kernels (core/engine/compiled.py) in one cache for every test and every process
# they start (qgis_process in throwaway profiles too): compiled once, not once per profile.
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                                      "build", "numba-cache"))

settings.register_profile("ci", max_examples=300, derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("long", max_examples=5000, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile("ci")


def pytest_addoption(parser):
    parser.addoption("--golden-print", action="store_true",
                     help="print the golden digests of tests/core/test_golden.py as they come out")
