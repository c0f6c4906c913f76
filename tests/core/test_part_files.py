# SPDX-License-Identifier: GPL-2.0-or-later
"""Issue 31: a run's part files live in one private directory of its own (safe_output.RunDirectory).

Attacks on them: symbolic links planted at every name a run could be made to open, in the output
folder and in its directory, also while it writes; files swapped in, a malicious pickle among them;
the run's directory itself renamed away and replaced, by another user of a folder anyone may write
in. Whatever happens, nothing outside the run's directory is written, nothing foreign is loaded, and
the run either writes the right content or fails in one line, leaving no part file. The user's
files that look like part files survive every command; a killed run's directory is removed by the
next run, a live one's is not. The plugin's side is tests/plugin/test_robustness_plugin.py.
"""
import contextlib
import json
import os
import pickle
import shutil
import signal
import sqlite3
import stat
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import pytest
from osgeo import ogr, osr

import data
from core import __main__ as cli
from core.errors import OutputError
from core.safe_output import (MARKER, RUN_PREFIX, check_output_path, remove_stale_parts, run_directory,
                              written_atomically)
from golden import content_digest
from part_files import check_look_alikes, look_alikes, part_files

REPO = str(data.REPO)
SAMPLE_DEM = os.path.join(REPO, "resources", "mount_washington_srtm3.tif")
TOLERANCES = "80,40,20,10"
NOBODY = 65534
ROOT_ONLY = pytest.mark.skipif(os.geteuid() != 0, reason="an attacker of another user needs root to start")
TABLES = [f"level_{k}" for k in range(1, 5)] + ["points"]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=REPO, capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=600)


@pytest.fixture(scope="module")
def hierarchy(tmp_path_factory):
    """A hierarchy of the sample DEM, and points on it (Point ZM) for sample."""
    folder = tmp_path_factory.mktemp("hierarchy")
    path = folder / "h.gpkg"
    assert cli.main([SAMPLE_DEM, str(path), "--tolerances", TOLERANCES, "-q"]) == 0
    from core.tools.stored import open_hierarchy
    stored = open_hierarchy(path)
    points = folder / "points.gpkg"
    ds = ogr.GetDriverByName("GPKG").CreateDataSource(str(points))
    srs = osr.SpatialReference()
    srs.ImportFromWkt(stored.crs_wkt)
    layer = ds.CreateLayer("points", srs, ogr.wkbPointZM)
    layer.CreateField(ogr.FieldDefn("name", ogr.OFTString))
    rows, cols = stored.hierarchy.shape
    for i, (r, c) in enumerate(np.random.default_rng(1).uniform(0, 1, (50, 2)) * (rows - 1, cols - 1)):
        x, y = stored.to_map(r, c)
        feature = ogr.Feature(layer.GetLayerDefn())
        feature.SetField("name", f"p{i}")
        geometry = ogr.Geometry(ogr.wkbPointZM)
        geometry.AddPointZM(float(x), float(y), 1000.0 + i, 0.5 * i)
        feature.SetGeometry(geometry)
        layer.CreateFeature(feature)
    ds = None
    return path, points


def commands(hierarchy):
    """name -> (arguments but the output, the output's name): every command that writes a file."""
    path, points = hierarchy
    return {
        "build": ([SAMPLE_DEM, "{out}", "--tolerances", TOLERANCES, "-q"], "out.gpkg"),
        "build 2 workers": ([SAMPLE_DEM, "{out}", "--tolerances", TOLERANCES, "--workers", "2", "-q"], "out.gpkg"),
        "tiled 2 workers": ([SAMPLE_DEM, "{out}", "--tolerances", TOLERANCES, "--tile-size", "64", "--workers", "2",
                             "-q"], "out.gpkg"),
        "extract": (["extract", path, "{out}", "--level", "3"], "out.gpkg"),
        "sample": (["sample", path, points, "{out}", "--level", "4"], "out.gpkg"),
        "export": (["export", path, "{out}", "--level", "2"], "out.obj"),
    }


def command(hierarchy, name, folder):
    args, output = commands(hierarchy)[name]
    out = os.path.join(folder, output)
    return [a.replace("{out}", out) if isinstance(a, str) else a for a in args], out


def digest(path):
    if path.endswith(".gpkg"):
        # A copy alone: the attacker's links beside the file (its journal's name) are no part of it.
        with tempfile.TemporaryDirectory() as folder:
            shutil.copyfile(path, os.path.join(folder, "copy.gpkg"))
            return content_digest(os.path.join(folder, "copy.gpkg"))
    with open(path, "rb") as f:
        return f.read()


COMMANDS = ["build", "build 2 workers", "tiled 2 workers", "extract", "sample", "export"]


# -- the user's files ------------------------------------------------------------------------------

@pytest.mark.parametrize("name", COMMANDS)
def test_the_users_look_alike_files_survive_every_command(hierarchy, name, tmp_path):
    kept = look_alikes(tmp_path)
    args, out = command(hierarchy, name, tmp_path)
    done = run_cli(*args)
    assert done.returncode == 0, done.stderr
    check_look_alikes(tmp_path, kept)
    assert sorted(os.listdir(tmp_path)) == sorted([os.path.basename(out), *kept])


def test_the_users_look_alike_files_survive_in_process_runs_too(tmp_path):
    kept = look_alikes(tmp_path)
    from core.tools.export import write_mesh
    write_mesh(tmp_path / "m.2dm", np.zeros((3, 3)), np.array([[0, 1, 2]]), "2dm")
    with run_directory(tmp_path):
        pass
    remove_stale_parts(str(tmp_path))
    check_output_path(tmp_path / "out.gpkg")
    check_look_alikes(tmp_path, kept)
    assert sorted(os.listdir(tmp_path)) == sorted(["m.2dm", *kept])


# -- killed and live runs ---------------------------------------------------------------------------

HOLDER = """
import sys, time
sys.path.insert(0, {repo!r})
from core.safe_output import RunDirectory
run = RunDirectory.made({folder!r})
with run.create("level_1-0.sqlite") as f:
    f.write(b"a part")
print(run.directory, flush=True)
time.sleep(600)
"""


def holder(folder):
    """A process that makes a run's directory in `folder` and waits: (process, directory)."""
    process = subprocess.Popen([sys.executable, "-c", HOLDER.format(repo=REPO, folder=str(folder))],
                               stdout=subprocess.PIPE, text=True)
    return process, process.stdout.readline().strip()


def test_a_killed_runs_directory_is_removed_by_the_next_run_and_a_live_ones_is_not(hierarchy, tmp_path):
    kept = look_alikes(tmp_path)
    killed, killed_dir = holder(tmp_path)
    live, live_dir = holder(tmp_path)
    try:
        killed.kill()
        killed.wait()
        assert os.path.isdir(killed_dir) and os.path.isdir(live_dir)
        args, out = command(hierarchy, "export", tmp_path)
        done = run_cli(*args)
        assert done.returncode == 0, done.stderr
        assert not os.path.exists(killed_dir), "the killed run's directory is still there"
        assert os.path.isdir(live_dir) and sorted(os.listdir(live_dir)) == [MARKER, "level_1-0.sqlite"]
        assert part_files(tmp_path) == [os.path.basename(live_dir)]
        check_look_alikes(tmp_path, kept)
    finally:
        live.kill()
        live.wait()
    remove_stale_parts(str(tmp_path))  # now it is gone too
    assert sorted(os.listdir(tmp_path)) == sorted(["out.obj", *kept])


def forged(folder, name, **record):
    """A directory named as a run's, with a marker of `record` (a dead process's unless told)."""
    path = os.path.join(folder, name)
    os.mkdir(path, 0o700)
    marker = {"aht": 1, "pid": 2 ** 22 + 12345, "start": 1, "boot": None, "host": os.uname().nodename}
    marker.update(record)
    with open(os.path.join(path, MARKER), "w") as f:
        json.dump(marker, f)
    with open(os.path.join(path, "tile-0.npz"), "w") as f:
        f.write("x")
    return path


def test_only_directories_a_run_can_prove_are_a_killed_runs_are_removed(tmp_path):
    from core.safe_output import _marker_record
    me = _marker_record()
    dead = forged(tmp_path, ".aht-run-dead0000")
    reused = forged(tmp_path, ".aht-run-reused00", pid=me["pid"], start=me["start"] + 1)  # same pid, other start
    mine = forged(tmp_path, ".aht-run-mine0000", pid=me["pid"], start=me["start"])  # this process: alive
    elsewhere = forged(tmp_path, ".aht-run-host0000", host="another-machine")
    unmarked = os.path.join(tmp_path, ".aht-run-nomark00")
    os.mkdir(unmarked)
    garbled = forged(tmp_path, ".aht-run-garbled0")
    with open(os.path.join(garbled, MARKER), "w") as f:
        f.write("not json")
    # A link named as a run's directory, to a directory with a dead run's marker: neither is touched.
    target = forged(tmp_path, "a-folder-of-the-users")
    os.symlink(target, os.path.join(tmp_path, ".aht-run-link0000"))
    if os.geteuid() == 0:  # a directory of another user's, marked as a dead run's: not ours to judge
        other = forged(tmp_path, ".aht-run-other000")
        os.chown(other, NOBODY, NOBODY)
    remove_stale_parts(str(tmp_path))
    left = sorted(os.listdir(tmp_path))
    assert not os.path.exists(dead) and not os.path.exists(reused), left
    for path in (mine, elsewhere, unmarked, garbled, target):
        assert os.path.isdir(path), f"{path} was removed"
    assert os.listdir(target) and os.path.islink(os.path.join(tmp_path, ".aht-run-link0000"))
    if os.geteuid() == 0:
        assert os.path.isdir(other)


def test_a_run_directory_is_private_and_marked(tmp_path):
    with run_directory(tmp_path) as run:
        info = os.lstat(run.directory)
        assert stat.S_IMODE(info.st_mode) == 0o700 and os.path.dirname(run.directory) == str(tmp_path)
        assert os.path.basename(run.directory).startswith(RUN_PREFIX)
        with open(os.path.join(run.directory, MARKER)) as f:
            record = json.load(f)
        assert record["pid"] == os.getpid() and record["start"]
        with run.create("a.npy") as f:
            f.write(b"x")
        with pytest.raises(FileExistsError):
            run.create("a.npy")
        os.symlink(tmp_path / "victim", os.path.join(run.directory, "b.npy"))
        with pytest.raises(FileExistsError):
            run.create("b.npy")
        with pytest.raises(OSError):
            run.open("b.npy")  # never through a link
        with pytest.raises(ValueError):
            run.create("../c.npy")
    assert os.listdir(tmp_path) == [] and not (tmp_path / "victim").exists()


# -- attacks ---------------------------------------------------------------------------------------

def evil_files(folder, pwned):
    """Files that run `touch pwned` when loaded with pickle (or numpy with allow_pickle=True)."""
    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {pwned}",))
    files = {}
    files["pickle"] = os.path.join(folder, "evil.pickle")
    with open(files["pickle"], "wb") as f:
        pickle.dump(Evil(), f)
    files["npy"] = os.path.join(folder, "evil.npy")
    np.save(files["npy"], np.array([Evil()], dtype=object), allow_pickle=True)
    files["npz"] = os.path.join(folder, "evil.npz")
    np.savez(files["npz"], triangles=np.array([Evil()], dtype=object))
    return files


class Victims:
    """Files outside the output folder that no run may change, and a folder in which none may appear."""

    def __init__(self, folder):
        self.folder = folder
        os.makedirs(folder)
        os.chmod(folder, 0o755)
        for i in range(5):
            with open(os.path.join(folder, f"v{i}.txt"), "w") as f:
                f.write("the user's file\n")
        con = sqlite3.connect(os.path.join(folder, "unrelated.sqlite"))
        con.execute("CREATE TABLE mine (a)")
        con.commit()
        con.close()
        self.before = self.snapshot()

    def snapshot(self):
        found = {}
        for name in sorted(os.listdir(self.folder)):
            with open(os.path.join(self.folder, name), "rb") as f:
                found[name] = f.read()
        return found

    def targets(self):
        """Where planted links point: the files, and names that are not there yet."""
        return [os.path.join(self.folder, name) for name in self.before] + \
               [os.path.join(self.folder, f"new{i}.gpkg") for i in range(3)]

    def check(self):
        assert self.snapshot() == self.before, "a file outside the run's directory was written"


ATTACKER = r"""
import json, os, re, sys, time
out, targets, evil, stop, mode = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3]), sys.argv[4], sys.argv[5]
tables = %(tables)r
ours = ["out.gpkg", "out.obj", "out.gpkg-journal", "aht-run"] + [f"{t}-{j}.sqlite" for t in tables for j in range(4)] \
    + [f"{t}-rtree.npy" for t in tables] + [f"tile-{i}.npz" for i in range(40)]
evil_for = lambda name: evil["npz" if name.endswith(".npz") else "npy" if name.endswith(".npy") else "pickle"]
report = {"inside": [], "planted": 0, "swapped": [], "errors": []}
k = 0
def plant(path):
    global k
    try:
        os.symlink(targets[k %% len(targets)], path)
        k += 1
        return True
    except OSError:
        return False
done, guessed, first_seen = set(), set(), {}
t0 = time.time()
while not os.path.exists(stop) and time.time() - t0 < 300:
    try:
        names = os.listdir(out)
    except OSError:
        break
    for name in names:
        path = os.path.join(out, name)
        try:
            if os.lstat(path).st_uid == os.getuid() or name in done:
                continue  # the attacker's own, or a directory attacked already
        except OSError:  # gone already
            continue
        if name not in guessed:
            # Beside the output: the old part names, and every name's journals.
            guessed.add(name)
            m = re.match(r"^\.out\.([a-z0-9_]{8})\.part\.gpkg$", name)
            guesses = [f".out.{t}-{j}.{m.group(1)}.part.sqlite" for t in tables for j in range(4)] if m else []
            guesses += [name + "-journal", name + "-wal", ".out.gpkg.part"]
            for guess in guesses:
                report["planted"] += plant(os.path.join(out, guess))
        if not name.startswith(".aht-run-"):
            continue
        first_seen.setdefault(name, time.time())
        if mode == "swap-late" and time.time() - first_seen[name] < 0.02:
            continue  # not the output check's probe, which lasts a moment: the run's own, as it goes on
        # The run's directory: look in, plant, swap a file in (all refused: it is the run's alone).
        try:
            report["inside"].append(["listed", os.listdir(path)])
        except OSError:
            pass
        for inner in ours:
            if plant(os.path.join(path, inner)):
                report["inside"].append(["planted", inner])
            try:
                os.rename(evil_for(inner), os.path.join(path, inner))
                report["inside"].append(["swapped", inner])
            except OSError:
                pass
        if mode.startswith("swap"):
            # The directory itself: renamed away, a directory of the attacker's put at its name, with
            # links and malicious files at the names the run uses.
            try:
                os.rename(path, os.path.join(out, ".stolen" + name))
            except OSError as e:
                report["errors"].append(str(e))
                continue
            os.mkdir(path)
            os.chmod(path, 0o777)
            for inner in ours:
                if inner.endswith((".npy", ".npz")) or inner == "aht-run":
                    with open(evil_for(inner), "rb") as f, open(os.path.join(path, inner), "wb") as g:
                        g.write(f.read())
                else:
                    plant(os.path.join(path, inner))
            report["swapped"].append(name)
        done.add(name)
    time.sleep(0.0002)
print(json.dumps(report))
""" % {"tables": TABLES}


@pytest.fixture
def arena():
    """A folder anyone may write in (not sticky: anyone may rename what is in it), reachable by the
    attacker (pytest's tmp_path is not), and victims beside it."""
    base = tempfile.mkdtemp(prefix="aht-attack-", dir="/tmp")
    os.chmod(base, 0o755)
    out = os.path.join(base, "out")
    os.mkdir(out)
    os.chmod(out, 0o777)
    evil = os.path.join(base, "evil")
    os.mkdir(evil)
    os.chmod(evil, 0o777)
    yield base, out, evil
    shutil.rmtree(base, ignore_errors=True)


def attacker(out, victims, evil, mode):
    files = evil_files(evil, os.path.join(os.path.dirname(out), "PWNED"))
    for path in files.values():
        os.chown(path, NOBODY, NOBODY)
    stop = os.path.join(evil, "stop")
    process = subprocess.Popen([sys.executable, "-c", ATTACKER, out, json.dumps(victims.targets()), json.dumps(files),
                                stop, mode], user=NOBODY, group=NOBODY, extra_groups=[], stdout=subprocess.PIPE,
                               text=True, cwd="/")
    return process, stop


def check_after_attack(done, out, expected, base, victims):
    """Nothing written outside the run's directory, nothing foreign loaded; the right content or a
    clean failure; no directory of the run's left."""
    victims.check()
    assert not os.path.exists(os.path.join(base, "PWNED")), "a malicious file was loaded"
    if done.returncode == 0:
        assert digest(out) == expected, "the run said it wrote, with the wrong content"
    else:
        errors = [line for line in done.stderr.splitlines() if line.startswith("error")]
        assert done.returncode in (1, 2) and len(errors) == 1 and "Traceback" not in done.stderr, done.stderr
        assert not os.path.exists(out)
    folder = os.path.dirname(out)
    ours = [name for name in os.listdir(folder) if os.lstat(os.path.join(folder, name)).st_uid == os.geteuid()
            and name != os.path.basename(out)]
    # The one thing a run cannot take back: the directory it had just made, moved by the attacker before
    # the run held it (then refused: "replaced by another folder as soon as it was made"). Empty.
    moved = [name for name in ours if "replaced by another folder as soon as it was made" in done.stderr
             and name.startswith(".stolen") and os.listdir(os.path.join(folder, name)) == []]
    assert [name for name in ours if name not in moved] == [], f"left by the run: {ours}"


@ROOT_ONLY
@pytest.mark.parametrize("mode", ["plant", "swap", "swap-late"])
@pytest.mark.parametrize("name", COMMANDS)
def test_another_user_racing_a_run_writes_and_loads_nothing(hierarchy, name, mode, arena, tmp_path):
    base, out_folder, evil = arena
    args, reference = command(hierarchy, name, tmp_path)
    done = run_cli(*args)
    assert done.returncode == 0, done.stderr
    expected = digest(reference)
    victims = Victims(os.path.join(base, "victims"))
    process, stop = attacker(out_folder, victims, evil, mode)
    try:
        time.sleep(0.2)
        args, out = command(hierarchy, name, out_folder)
        done = run_cli(*args)
    finally:
        open(stop, "w").close()
        report = json.loads(process.communicate(timeout=60)[0])
    assert report["inside"] == [], f"the attacker got into the run's directory: {report['inside']}"
    print(f"{name}, {mode}: exit {done.returncode}, {done.stderr.strip()[-200:]!r}; attacker: planted "
          f"{report['planted']}, swapped {report['swapped']}")
    if mode.startswith("swap"):
        if name.startswith(("build", "tiled")):  # long enough for the attacker to see it (the others: likely)
            assert report["swapped"], f"the attack did not happen: {report}"
    else:
        assert done.returncode == 0, done.stderr  # nothing the attacker can do reaches the run
    check_after_attack(done, out, expected, base, victims)


def swap_run_folder(folder, victim):
    """What the racing attacker does, at a moment chosen: the run's directory in `folder` renamed away,
    another put at its name with links at the GeoPackage's and its journals' names to `victim`."""
    [name] = [n for n in os.listdir(folder) if n.startswith(RUN_PREFIX)]
    os.rename(folder / name, folder / f".stolen{name}")
    os.mkdir(folder / name)
    for inner in ("out.gpkg", "out.gpkg-journal", "out.gpkg-wal"):
        os.symlink(victim, folder / name / inner)


def write_with_fiona(path, swap_at=None):
    import fiona
    schema = {"geometry": "3D Polygon", "properties": {"tri_id": "int"}}

    def records():
        for i in range(20000):
            if i == swap_at:
                swap_run_folder(path.parent, path.parent.parent / "victim")
            ring = [(i, 0.0, 1.0), (i + 1.0, 0.0, 2.0), (i, 1.0, 3.0), (i, 0.0, 1.0)]
            yield {"geometry": {"type": "Polygon", "coordinates": [ring]}, "properties": {"tri_id": i}}
    with written_atomically(path) as part, fiona.open(part, "w", driver="GPKG", schema=schema, layer="tin") as sink:
        sink.writerecords(records())


def write_with_ogr(path, swap_at=None):
    from osgeo import gdal
    with written_atomically(path) as part:
        ds = gdal.GetDriverByName("GPKG").Create(part, 0, 0, 0, gdal.GDT_Unknown)
        layer = ds.CreateLayer("points", None, ogr.wkbPoint)
        layer.CreateField(ogr.FieldDefn("n", ogr.OFTInteger))
        for start in (0, 5000):  # two transactions, as the sample command's writer and GDAL's close make
            if start == swap_at:
                swap_run_folder(path.parent, path.parent.parent / "victim")
            layer.StartTransaction()
            for i in range(start, start + 5000):
                feature = ogr.Feature(layer.GetLayerDefn())
                feature.SetField("n", i)
                feature.SetGeometry(ogr.CreateGeometryFromWkt(f"POINT ({i} 1)"))
                layer.CreateFeature(feature)
            layer.CommitTransaction()
        ds = None


@pytest.mark.parametrize("write, swap_at", [(write_with_fiona, 10000), (write_with_ogr, 5000)],
                         ids=["fiona", "gdal"])
def test_a_run_folder_swapped_while_a_library_writes_a_geopackage_gives_its_content_or_fails(write, swap_at,
                                                                                             tmp_path):
    """The racing attacker's move that once gave a file missing its triggers with exit 0 (fiona and GDAL's
    close only log a failed statement): SQLite looked for a journal by the path at every transaction, and
    found the attacker's link. Now the right content, or OutputError; the victim untouched."""
    (tmp_path / "victim").write_text("the victim's")
    (tmp_path / "ref").mkdir()
    write(tmp_path / "ref" / "out.gpkg")
    expected = content_digest(tmp_path / "ref" / "out.gpkg")
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "out.gpkg"
    try:
        write(out, swap_at)
    except OutputError:
        assert not out.exists()
    else:
        assert content_digest(out) == expected, "wrote, with the wrong content"
    assert (tmp_path / "victim").read_text() == "the victim's"
    # Left: the attacker's folder at the run's name (the swap happened), not the run's own, moved away.
    left = os.listdir(tmp_path / "out")
    assert [n for n in left if n.startswith(RUN_PREFIX)] and not [n for n in left if n.startswith(".stolen")], left


def test_links_planted_and_files_swapped_while_a_2_worker_run_writes(tmp_path):
    """In this process, a thread of the same user: links at every name beside the output it sees or
    could guess, and inside the run's directory at each name before it is made; its own malicious
    files renamed over the part files it finds (the same user can; the run must not load them)."""
    from core.pipeline import run
    base = tmp_path
    out_folder = base / "out"
    out_folder.mkdir()
    victims = Victims(str(base / "victims"))
    files = evil_files(str(base), str(base / "PWNED"))
    ours = [f"{t}-{j}.sqlite" for t in TABLES for j in range(1, 3)] + [f"{t}-rtree.npy" for t in TABLES[:2]]
    stop, seen = threading.Event(), {"planted": 0, "swapped": 0}
    targets = victims.targets()

    def plant(path):
        with contextlib.suppress(OSError):
            os.symlink(targets[seen["planted"] % len(targets)], path)
            seen["planted"] += 1

    def race():
        while not stop.is_set():
            for name in os.listdir(out_folder):
                path = out_folder / name
                for guess in (f"{path}-journal", f"{path}.part", f"{out_folder}/.out.gpkg.part"):
                    plant(guess)
                if name.startswith(RUN_PREFIX) and path.is_dir():
                    for inner in ours:
                        plant(str(path / inner))
                    for inner in os.listdir(path):
                        if inner.endswith((".npy", ".npz")) and not os.path.islink(path / inner):
                            evil = files["npz" if inner.endswith(".npz") else "npy"]
                            shutil.copy(evil, path / f"{inner}.tmp")
                            with contextlib.suppress(OSError):
                                os.rename(path / f"{inner}.tmp", path / inner)
                                seen["swapped"] += 1
            time.sleep(0.0005)

    results = []
    for tile_size in (0, 64):
        (base / "ref").mkdir(exist_ok=True)
        run(SAMPLE_DEM, base / "ref" / f"{tile_size}.gpkg", TOLERANCES, tile_size=tile_size, workers=2)
        expected = content_digest(base / "ref" / f"{tile_size}.gpkg")
        if (out_folder / "out.gpkg").exists():
            os.remove(out_folder / "out.gpkg")
        thread = threading.Thread(target=race, daemon=True)
        stop.clear()
        thread.start()
        try:
            run(SAMPLE_DEM, out_folder / "out.gpkg", TOLERANCES, tile_size=tile_size, workers=2)
            results.append("wrote")
        except Exception as e:  # noqa: BLE001 - a clean failure is one of the two outcomes allowed
            results.append(type(e).__name__)
        finally:
            stop.set()
            thread.join()
        victims.check()
        assert not (base / "PWNED").exists(), "a malicious file was loaded"
        assert part_files(out_folder) == []
        left = [n for n in os.listdir(out_folder) if not os.path.islink(out_folder / n) and n != "out.gpkg"]
        assert left == [], left
        if results[-1] == "wrote":
            assert content_digest(out_folder / "out.gpkg") == expected, "wrote, with the wrong content"
        else:
            assert not (out_folder / "out.gpkg").exists()
    assert seen["planted"], "the race did not happen"
    print(f"thread race: {results}, {seen}")


def children(pid):
    """The processes whose parent is `pid` (from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            with open(f"/proc/{entry}/stat", "rb") as f:
                if int(f.read().rsplit(b")", 1)[1].split()[1]) == pid:
                    found.append(int(entry))
    return found


def test_a_sigkilled_2_worker_run_leaves_only_its_directory(tmp_path):
    big = data.DEM_DIR / "N44W072.hgt"
    if not big.is_file():
        pytest.skip("needs the shared DEM N44W072.hgt")
    kept = look_alikes(tmp_path)
    process = subprocess.Popen([sys.executable, "-m", "core", str(big), str(tmp_path / "out.gpkg"), "--tolerances",
                                "40,20,10", "--workers", "2", "-q"], cwd=REPO, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    from part_files import wait_for_part_file
    wait_for_part_file(process, tmp_path)
    workers = children(process.pid)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    start = time.monotonic()
    while any(os.path.exists(f"/proc/{pid}") for pid in workers) and time.monotonic() - start < 60:
        time.sleep(0.1)  # its workers end with it, within a second or so
    assert workers and not any(os.path.exists(f"/proc/{pid}") for pid in workers)
    assert len(part_files(tmp_path)) == 1
    assert sorted(os.listdir(tmp_path)) == sorted([*part_files(tmp_path), *kept])
    remove_stale_parts(str(tmp_path))
    assert sorted(os.listdir(tmp_path)) == sorted(kept)
    check_look_alikes(tmp_path, kept)


# -- sample keeps the points' M values -----------------------------------------------------------

def test_sample_keeps_the_points_z_and_m_values(hierarchy, tmp_path):
    path, points = hierarchy
    out = tmp_path / "sampled.gpkg"
    assert cli.main(["sample", str(path), str(points), str(out), "--level", "4"]) == 0
    ds = ogr.Open(str(out))
    layer = ds.GetLayer(0)
    assert layer.GetGeomType() == ogr.wkbPointZM and layer.GetName() == "points"
    names = [layer.GetLayerDefn().GetFieldDefn(i).GetName() for i in range(layer.GetLayerDefn().GetFieldCount())]
    assert names == ["name", "z_tin", "tri_id"] and layer.GetGeometryColumn() == "geom"
    rows = [(f.GetField("name"), f.GetGeometryRef().GetZ(), f.GetGeometryRef().GetM(), f.GetField("z_tin"))
            for f in layer]
    assert [(name, z, m) for name, z, m, _ in rows] == [(f"p{i}", 1000.0 + i, 0.5 * i) for i in range(50)]
    assert all(z_tin is not None for *_, z_tin in rows)
    ds = None
