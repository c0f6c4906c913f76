# SPDX-License-Identifier: GPL-2.0-or-later
"""The terrain pyramid in a real client: docs/viewer (CesiumJS) in Debian's chromium, headless.

The sample DEM's hierarchy (80,40,20,10) is exported as terrain, docs/viewer/serve.py serves it with
CesiumJS on 127.0.0.1, and chromium (WebGL through SwiftShader: no GPU needed) opens the page. It is driven
over the DevTools protocol on a pipe (--remote-debugging-pipe: NUL-separated JSON on fds 3 and 4, so the
standard library is enough). CesiumJS is npm's `cesium`, installed once into ~/.cache/aht (outside the
repository, where `make lint` would read it); the test is skipped only when the npm registry cannot be
reached. chromium comes with `make deps`.
"""
import base64
import json
import os
import re
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from osgeo import gdal

from core.tools import terrain
from core.tools.stored import open_hierarchy

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "resources" / "mount_washington_srtm3.tif"
TOLERANCES = "80,40,20,10"
SCREENSHOT = ROOT / "build" / "viewer.png"  # build/ is not tracked: docs/viewer.png is a copy chosen by hand
sys.path.insert(0, str(ROOT / "docs" / "viewer"))
import serve  # noqa: E402  (docs/viewer is not a package)

sys.path.remove(str(ROOT / "docs" / "viewer"))
WIDTH, HEIGHT = 1280, 720


@pytest.fixture(scope="module")
def cesium():
    """Build/Cesium of npm's cesium (serve.CESIUM_VERSION), installed into the user's cache the first time."""
    try:
        return Path(serve.install_cesium())
    except serve.InstallError as e:
        if e.offline:
            pytest.skip(f"cesium@{serve.CESIUM_VERSION} cannot be installed: {e}")
        raise AssertionError(str(e)) from None


@pytest.fixture(scope="module")
def pyramid(tmp_path_factory):
    folder = tmp_path_factory.mktemp("viewer")
    gpkg, tiles = folder / "mw.gpkg", folder / "tiles"
    subprocess.run([sys.executable, "-m", "core", str(SAMPLE), str(gpkg), "--tolerances", TOLERANCES, "--quiet"],
                   check=True, cwd=ROOT, capture_output=True)
    figures = terrain.write_terrain(gpkg, tiles, workers=1)
    return gpkg, tiles, figures


class Chromium:
    """Debian's chromium, headless, driven over the DevTools protocol on a pipe."""

    def __init__(self, args, log):
        commands_read, self._commands = os.pipe()
        self._replies, replies_write = os.pipe()

        def on_fds_3_and_4():
            os.dup2(commands_read, 3)
            os.dup2(replies_write, 4)

        self.proc = subprocess.Popen(args + ["--remote-debugging-pipe"], preexec_fn=on_fds_3_and_4, pass_fds=(3, 4),
                                     stdin=subprocess.DEVNULL, stdout=log, stderr=log)
        os.close(commands_read)
        os.close(replies_write)
        self._buffer, self._id, self.events = b"", 0, []

    def _message(self, timeout):
        while b"\0" not in self._buffer:
            if not select.select([self._replies], [], [], timeout)[0]:
                raise TimeoutError("chromium sent nothing")
            chunk = os.read(self._replies, 1 << 20)
            if not chunk:
                raise EOFError("chromium closed its pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def send(self, method, session=None, timeout=120, **params):
        """The result of one command; the events that come meanwhile are kept in self.events."""
        self._id += 1
        message = {"id": self._id, "method": method, "params": params}
        if session:
            message["sessionId"] = session
        os.write(self._commands, json.dumps(message).encode("utf-8") + b"\0")
        end = time.monotonic() + timeout
        while True:
            reply = self._message(max(0.01, end - time.monotonic()))
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            self.events.append(reply)

    def evaluate(self, session, expression, timeout=120):
        result = self.send("Runtime.evaluate", session=session, timeout=timeout, expression=expression,
                           awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in result:
            raise AssertionError(f"{expression[:80]}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def close(self):
        try:
            self.send("Browser.close", timeout=30)
        except (EOFError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(30)
        os.close(self._commands)
        os.close(self._replies)


def dem_posts():
    """The DEM's heights and its posts' longitudes and latitudes (cell centres)."""
    ds = gdal.Open(str(SAMPLE))
    dem = ds.GetRasterBand(1).ReadAsArray().astype(np.float64)
    gt = ds.GetGeoTransform()
    rows, cols = np.mgrid[0:dem.shape[0], 0:dem.shape[1]]
    return dem, gt[0] + (cols + 0.5) * gt[1], gt[3] + (rows + 0.5) * gt[5], gt


@pytest.fixture(scope="module")
def viewed(cesium, pyramid, tmp_path_factory):
    """What the page, the browser and the server reported, once the view on Mount Washington is loaded."""
    gpkg, tiles, figures = pyramid
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is not installed: `make deps` installs it"
    folder = tmp_path_factory.mktemp("browser")
    dem, post_lon, post_lat, _ = dem_posts()
    # Posts over the whole DEM, away from its border, and its highest one (Mount Washington's summit).
    picks = [(20, 20), (40, 160), (70, 100), (100, 40), (130, 130), (160, 70), (180, 180),
             np.unravel_index(np.argmax(dem), dem.shape)]
    samples = [(float(post_lon[r, c]), float(post_lat[r, c]), float(dem[r, c])) for r, c in picks]
    server_log = open(folder / "server.log", "w+")
    server = subprocess.Popen([sys.executable, str(ROOT / "docs" / "viewer" / "serve.py"), str(tiles), "--port", "0",
                               "--cesium", str(cesium)], stdout=subprocess.PIPE, stderr=server_log, text=True)
    browser_log = open(folder / "chromium.log", "w")
    browser = None
    try:
        url = server.stdout.readline().strip()
        assert url.startswith("http://127.0.0.1:"), url
        # Tests run as root: chromium's sandbox refuses root, hence --no-sandbox.
        browser = Chromium([chromium, "--headless=new", "--use-gl=angle", "--use-angle=swiftshader",
                            "--enable-unsafe-swiftshader", "--no-sandbox", "--no-first-run", "--mute-audio",
                            f"--window-size={WIDTH},{HEIGHT}", f"--user-data-dir={folder / 'profile'}",
                            "about:blank"], browser_log)
        page = next(t for t in browser.send("Target.getTargets")["targetInfos"] if t["type"] == "page")
        session = browser.send("Target.attachToTarget", targetId=page["targetId"], flatten=True)["sessionId"]
        for domain in ("Runtime", "Network", "Page", "Log"):
            browser.send(f"{domain}.enable", session=session)
        browser.send("Emulation.setDeviceMetricsOverride", session=session, width=WIDTH, height=HEIGHT,
                     deviceScaleFactor=1, mobile=False)
        start = time.monotonic()
        browser.send("Page.navigate", session=session, url=url)
        status = None
        while time.monotonic() - start < 300:
            status = json.loads(browser.evaluate(session, "JSON.stringify(window.aht ? window.aht.status : null)"))
            if status and status["stage"] in ("loaded", "failed"):
                break
            time.sleep(1)
        seconds = time.monotonic() - start
        assert status and status["stage"] == "loaded", (seconds, status)
        shot = browser.send("Page.captureScreenshot", session=session, format="png")
        png = base64.b64decode(shot["data"])
        SCREENSHOT.parent.mkdir(exist_ok=True)
        SCREENSHOT.write_bytes(png)
        (folder / "viewer.png").write_bytes(png)
        # The heights CesiumJS gives at the posts from the most detailed tiles there (rejecting on a failed
        # tile), and the one the rendered globe gives at the summit (from the tiles it drew).
        points = json.dumps([s[:2] for s in samples])
        sampled = json.loads(browser.evaluate(session, f"""(async () => {{
            const points = {points}.map((p) => Cesium.Cartographic.fromDegrees(p[0], p[1]));
            const out = await Cesium.sampleTerrainMostDetailed(window.aht.viewer.terrainProvider, points, true);
            return JSON.stringify(out.map((c) => c.height));
        }})()"""))
        rendered = browser.evaluate(session, f"""window.aht.viewer.scene.globe.getHeight(
            Cesium.Cartographic.fromDegrees({samples[-1][0]}, {samples[-1][1]}))""")
        after = json.loads(browser.evaluate(session, "JSON.stringify(window.aht.status)"))
    finally:
        if browser is not None:
            browser.close()
        server.terminate()
        server.wait(30)
        server_log.flush()
    server_log.seek(0)
    requests = re.findall(r'"GET /tiles/(\d+)/(\d+)/(\d+)\.terrain\S* HTTP/1\.1" (\d+)', server_log.read())
    return {"status": status, "after": after, "seconds": seconds, "events": browser.events, "png": png,
            "requests": [tuple(map(int, r)) for r in requests], "samples": samples, "sampled": sampled,
            "rendered": rendered, "figures": figures, "gpkg": gpkg, "tiles": tiles, "folder": folder}


def test_the_provider_reads_layer_json_with_normals_and_metadata(viewed):
    provider = viewed["status"]["provider"]
    assert provider["hasVertexNormals"] is True and provider["hasMetadata"] is True
    assert provider["rectangle"] == [-180, -90, 180, 90]


def test_tiles_of_every_zoom_are_requested_and_decoded_without_error(viewed):
    """The server sent every tile asked for (200) and each was on disk; CesiumJS decoded tiles of every
    zoom, 0 to 12, both roots among them (the empty east one too); no error from the provider, the console,
    a script or the network."""
    requests, status, after = viewed["requests"], viewed["status"], viewed["after"]
    on_disk = {(int(p.parts[-3]), int(p.parts[-2]), int(p.stem)) for p in Path(viewed["tiles"]).glob("*/*/*.terrain")}
    assert requests and all(code == 200 for *_, code in requests), requests
    assert {r[:3] for r in requests} <= on_disk
    assert {(0, 0, 0), (0, 1, 0)} <= {r[:3] for r in requests}
    requested = {z: sum(1 for r in requests if r[0] == z) for z in range(13)}
    decoded = {int(z): n for z, n in status["decoded"].items()}
    assert sorted(decoded) == list(range(13)), decoded
    assert decoded[0] == 2 and sum(decoded.values()) >= 30
    assert all(decoded[z] <= requested[z] for z in decoded), (decoded, requested)
    assert status["errors"] == [] and after["errors"] == [] and after["renderErrors"] == []
    bad = [e for e in viewed["events"] if e.get("method") in ("Runtime.exceptionThrown", "Network.loadingFailed")
           or (e.get("method") == "Runtime.consoleAPICalled" and e["params"]["type"] in ("error", "assert"))
           or (e.get("method") == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")]
    assert bad == []
    print(f"viewer: loaded in {viewed['seconds']:.1f} s; tiles requested per zoom {requested}, decoded {decoded}")


def test_sampled_heights_are_the_dems_within_the_finest_levels_bound(viewed):
    """sampleTerrainMostDetailed at DEM posts is within the finest level's bound of the DEM, plus one height
    step of a zoom-12 tile and what a step of u and of v moves on the steepest slope (the 16-bit grid)."""
    dem, _, _, gt = dem_posts()
    finest = terrain.level_bound(open_hierarchy(viewed["gpkg"]).hierarchy.levels[-1])
    quantum = 180.0 / 2 ** 12 / terrain.QUANTUM  # degrees a u or v step at zoom 12
    dz_dx = np.abs(np.diff(dem, axis=1)).max() / abs(gt[1])  # metres per degree
    dz_dy = np.abs(np.diff(dem, axis=0)).max() / abs(gt[5])
    allowed = finest + (dem.max() - dem.min()) / terrain.QUANTUM + 2 * (dz_dx + dz_dy) * quantum
    expected = np.array([s[2] for s in viewed["samples"]])
    got = np.array(viewed["sampled"], dtype=float)
    difference = np.abs(got - expected)
    assert np.isfinite(got).all() and (difference <= allowed).all(), (expected, got, allowed)
    assert expected[-1] == dem.max() > 1800  # the summit is among them
    # The globe as drawn holds our terrain: at the summit it is within the coarsest level's bound.
    coarsest = terrain.level_bound(open_hierarchy(viewed["gpkg"]).hierarchy.levels[0])
    assert viewed["rendered"] is not None and abs(viewed["rendered"] - expected[-1]) <= coarsest + allowed - finest
    print(f"viewer: {len(got)} heights, worst |DEM - CesiumJS| {difference.max():.2f} m (allowed {allowed:.2f} m); "
          f"drawn at the summit {viewed['rendered']:.1f} m, DEM {expected[-1]:.1f} m")


def test_the_screenshot_shows_shaded_terrain(viewed):
    """The picture: black space at the top (no imagery, no atmosphere), and below the middle, where the view
    looks onto the DEM, terrain lit and shaded by the tiles' normals: neither space, nor the white CesiumJS
    leaves where the globe has no triangles, nor one flat colour (a smooth ellipsoid would be)."""
    import matplotlib.image

    image = matplotlib.image.imread(viewed["folder"] / "viewer.png")[..., :3]
    assert image.shape[:2] == (HEIGHT, WIDTH)
    luminance = image @ np.array([0.299, 0.587, 0.114])
    assert luminance[40:100].mean() < 0.05
    ground = luminance[400:650, 300:1000]
    assert 0.2 < ground.mean() < 0.8 and (ground > 0.95).mean() < 0.01 and (ground < 0.05).mean() < 0.01
    assert ground.std() > 0.05
    print(f"viewer: screenshot {SCREENSHOT}; ground luminance mean {ground.mean():.3f}, std {ground.std():.3f}")


def test_make_demo_terrain_serves_the_sample_pyramid_headless(cesium, tmp_path):
    """`make demo-terrain` builds the sample's terrain hierarchy and pyramid, then serves the viewer with no
    display: its address comes on stdout, and the page, CesiumJS and layer.json are served from it."""
    import queue
    import threading
    import urllib.request

    make = shutil.which("make")
    assert make, "make is not installed (Debian: apt-get install make)"
    out = tmp_path / "demo"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}  # headless, as in CI
    with open(tmp_path / "stderr.log", "w") as err:
        proc = subprocess.Popen([make, "--no-print-directory", "demo-terrain", f"DEMO_TERRAIN={out}", "DEMO_PORT=0"],
                                cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err,
                                text=True, start_new_session=True)  # its own group: make and its server end together
    lines = queue.Queue()
    # A thread drains stdout, so that the wait for the address has a deadline and the pipe never fills.
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout] + [lines.put(None)],
                     daemon=True).start()
    try:
        url, seen, end = None, [], time.monotonic() + 120
        while url is None:
            try:
                line = lines.get(timeout=max(0.01, end - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no address from make demo-terrain in 120 s: {seen[-10:]}") from None
            assert line is not None, f"make demo-terrain ended ({proc.wait()}) without an address: " \
                                     f"{seen[-10:]} {(tmp_path / 'stderr.log').read_text()[-2000:]}"
            seen.append(line)
            if re.fullmatch(r"http://127\.0\.0\.1:\d+/\n", line):
                url = line.strip()
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"viewer.js" in page.read()
        with urllib.request.urlopen(url + "cesium/Cesium.js", timeout=30) as script:
            assert script.status == 200
        with urllib.request.urlopen(url + "tiles/layer.json", timeout=30) as reply:
            layer = json.loads(reply.read())
        figures = (out / "tiles").glob("*/*/*.terrain")
        zooms = {int(path.parts[-3]) for path in figures}
        assert layer["format"] == terrain.FORMAT and layer["maxzoom"] == max(zooms) and layer["maxzoom"] >= 12
        # auto-terrain: one level a zoom from the first fitting one, so the finest zooms take distinct levels.
        levels = open_hierarchy(out / "mount_washington_tin.gpkg").hierarchy.levels
        assert len(levels) >= 5 and [float(lv.tolerance) for lv in levels] == sorted(
            (float(lv.tolerance) for lv in levels), reverse=True)
        assert proc.poll() is None, "the server stopped on its own"
        assert "no display" in (tmp_path / "stderr.log").read_text()
    finally:
        try:
            os.killpg(proc.pid, 15)
        except ProcessLookupError:
            pass
        proc.wait(30)
