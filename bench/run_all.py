# SPDX-License-Identifier: GPL-2.0-or-later
"""`make bench`: put pydelatin and pymartini (PyPI) in a venv beside Debian's packages, then run
bench.report in it. Arguments are passed on (e.g. --smoke); when PyPI cannot be reached,
--no-anchors is added and the comparisons with those two are left out."""
import os
import subprocess
import sys
import venv

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.join(REPO, "build", "bench-venv")
ANCHORS = ("pydelatin==0.4.0", "pymartini==0.6.0")


def main():
    python = os.path.join(VENV, "bin", "python")
    if not os.path.exists(python):
        # Debian's numpy, GDAL and matplotlib stay visible: only the anchors come from PyPI.
        venv.EnvBuilder(system_site_packages=True, with_pip=True).create(VENV)
    arguments = sys.argv[1:]
    check = subprocess.run([python, "-c", "import pydelatin, pymartini"], capture_output=True)
    if check.returncode:
        # A machine that cannot reach PyPI still runs our own benchmarks, and says what it left out.
        done = subprocess.run([python, "-m", "pip", "install", "--quiet", "--timeout", "30", "--retries", "1",
                               *ANCHORS], capture_output=True, text=True, stdin=subprocess.DEVNULL)
        if done.returncode:
            reason = (done.stderr.strip().splitlines() or ["pip failed"])[-1]
            print(f"bench: cannot install {' and '.join(ANCHORS)} from PyPI ({reason}): "
                  "the comparisons with them are left out", file=sys.stderr, flush=True)
            arguments.append("--no-anchors")
    # tests/ holds the independent checker the benchmark runs on every whole tile.
    env = dict(os.environ, GDAL_PAM_ENABLED="NO", PYTHONPATH=os.pathsep.join([REPO, os.path.join(REPO, "tests")]))
    # pyproj looks for its data under the venv's prefix; Debian keeps it in /usr/share/proj.
    if os.path.isdir("/usr/share/proj"):
        env.setdefault("PROJ_DATA", "/usr/share/proj")
    sys.exit(subprocess.run([python, "-m", "bench.report", *arguments], cwd=REPO, env=env).returncode)


if __name__ == "__main__":
    main()
