# SPDX-License-Identifier: GPL-2.0-or-later
"""Serve the terrain viewer (this folder), CesiumJS and a tile pyramid on 127.0.0.1.

    /usr/bin/python3 docs/viewer/serve.py TILES [--port 8000] [--cesium DIR] [--install-cesium] [--open]

then open http://127.0.0.1:8000/ . TILES is a folder written by `python3 -m core terrain`. CesiumJS is
npm's `cesium` package, installed once (--install-cesium, or install_cesium(): what `make demo-terrain`
and tests/core/test_viewer.py use) with

    npm install --prefix ~/.cache/aht/cesium-1.148.0 cesium@1.148.0

(outside the repository, where `make lint` would read it); --cesium names another Build/Cesium folder.
--open also opens the page with xdg-open, when there is one and a display (DISPLAY or WAYLAND_DISPLAY).

The paths served: / is this folder (index.html, viewer.js), /cesium/ is Build/Cesium and /tiles/ is
TILES. The .terrain files are gzipped on disk, as `core terrain` writes them, so they are sent as they
are with `Content-Encoding: gzip` (the browser inflates them before CesiumJS reads them). Only the
standard library: nothing to install but CesiumJS itself. One line per request goes to stderr
(http.server's log), which the viewer's test reads to count the tiles asked for.
"""
import argparse
import http.server
import os
import posixpath
import shutil
import subprocess
import sys
import tempfile
import urllib.parse

CESIUM_VERSION = "1.148.0"
HERE = os.path.dirname(os.path.abspath(__file__))
# Words in npm's errors that mean the registry could not be reached (the test skips on them, not fails).
OFFLINE = ("ENOTFOUND", "EAI_AGAIN", "ECONNREFUSED", "ECONNRESET", "ETIMEDOUT", "ENETUNREACH", "network request")
NPM_TIMEOUT = 900  # seconds; CesiumJS is about 100 MB unpacked


def default_cesium():
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(cache, "aht", f"cesium-{CESIUM_VERSION}", "node_modules", "cesium", "Build", "Cesium")


class InstallError(RuntimeError):
    """CesiumJS could not be installed; `offline`: because the npm registry could not be reached."""

    def __init__(self, message, offline=False):
        super().__init__(message)
        self.offline = offline


def install_cesium(build=None, log=None):
    """Build/Cesium of npm's cesium@CESIUM_VERSION: `build` (default default_cesium()) if it holds
    Cesium.js, else installed there with npm first. Raises InstallError."""
    log = log or (lambda message: None)
    build = os.path.abspath(build or default_cesium())
    if os.path.isfile(os.path.join(build, "Cesium.js")):
        return build
    npm = shutil.which("npm")
    if not npm:
        raise InstallError("expected npm (Node.js's; Debian: apt-get install npm) to install CesiumJS, got none "
                           "on PATH")
    target = os.path.abspath(os.path.join(build, *[os.pardir] * 4))  # .../cesium-VERSION, holding node_modules
    os.makedirs(os.path.dirname(target), exist_ok=True)
    log(f"installing cesium@{CESIUM_VERSION} with npm into {target}")
    # Into a fresh folder renamed at the end, so that an interrupted install is never taken for one.
    part = tempfile.mkdtemp(prefix=".cesium-", dir=os.path.dirname(target))
    try:
        try:
            done = subprocess.run([npm, "install", "--prefix", part, "--no-save", "--no-audit", "--no-fund",
                                   "--loglevel=error", f"cesium@{CESIUM_VERSION}"],
                                  capture_output=True, text=True, timeout=NPM_TIMEOUT, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise InstallError(f"npm install cesium@{CESIUM_VERSION}: expected it to end within {NPM_TIMEOUT} s, "
                               "got no end") from None
        if done.returncode:
            offline = any(word in done.stderr for word in OFFLINE)
            why = "the npm registry is unreachable" if offline else "npm failed"
            raise InstallError(f"npm install cesium@{CESIUM_VERSION}: {why}: {done.stderr.strip()[-300:]}",
                               offline=offline)
        shutil.rmtree(target, ignore_errors=True)
        os.rename(part, target)
    finally:
        shutil.rmtree(part, ignore_errors=True)
    if not os.path.isfile(os.path.join(build, "Cesium.js")):
        raise InstallError(f"npm install cesium@{CESIUM_VERSION}: expected {build}/Cesium.js, got no such file")
    return build


def open_in_browser(url):
    """Open `url` with xdg-open when there is a display to open it on; True if it was asked to."""
    opener = shutil.which("xdg-open")
    if not opener or not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    subprocess.Popen([opener, url], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     start_new_session=True)  # not ours to wait for: the browser outlives the server's run
    return True


class Handler(http.server.SimpleHTTPRequestHandler):
    roots = {}  # URL prefix -> folder, set by make_server

    extensions_map = dict(http.server.SimpleHTTPRequestHandler.extensions_map, **{
        ".terrain": "application/vnd.quantized-mesh",
        ".json": "application/json",
        ".js": "text/javascript",
        ".wasm": "application/wasm",
    })

    def translate_path(self, path):
        """The file for a URL path: its prefix picks the folder, and '..' and '.' parts are dropped so
        that nothing outside the three folders is served."""
        path = urllib.parse.unquote(urllib.parse.urlsplit(path).path)
        for prefix in sorted(self.roots, key=len, reverse=True):
            if path == prefix.rstrip("/") or path.startswith(prefix):
                rest = path[len(prefix):]
                parts = [p for p in posixpath.normpath("/" + rest).split("/") if p not in ("", ".", "..")]
                return os.path.join(self.roots[prefix], *parts)
        return os.path.join(self.roots["/"], "__missing__")

    def send_head(self):
        # Only a tile file sent as it is on disk is gzip: not a 404's HTML page (the browser would fail to
        # inflate it and report a decoding error instead of the missing tile).
        path = self.translate_path(self.path)
        self.gzipped = path.endswith(".terrain") and os.path.isfile(path)
        return super().send_head()

    def end_headers(self):
        if getattr(self, "gzipped", False):
            self.send_header("Content-Encoding", "gzip")
        # A pyramid rewritten in the same folder must not be mixed with the old one from the browser's cache.
        if self.path.startswith("/tiles/"):
            self.send_header("Cache-Control", "no-store")
        super().end_headers()


def make_server(tiles, cesium=None, port=8000, host="127.0.0.1"):
    cesium = os.path.abspath(cesium or default_cesium())
    tiles = os.path.abspath(tiles)
    if not os.path.isfile(os.path.join(cesium, "Cesium.js")):
        raise SystemExit(f"{cesium}: no Cesium.js there; install CesiumJS with\n"
                         f"    npm install --prefix {os.path.abspath(os.path.join(cesium, *[os.pardir] * 4))} "
                         f"cesium@{CESIUM_VERSION}\nor name its Build/Cesium folder with --cesium")
    if not os.path.isfile(os.path.join(tiles, "layer.json")):
        raise SystemExit(f"{tiles}: no layer.json there; write a pyramid with "
                         f"python3 -m core terrain HIERARCHY {tiles}")
    handler = type("ViewerHandler", (Handler,), {"roots": {"/": HERE, "/cesium/": cesium, "/tiles/": tiles}})
    return http.server.ThreadingHTTPServer((host, port), handler)


def main(argv=None):
    parser = argparse.ArgumentParser(description="Serve the terrain viewer, CesiumJS and a tile pyramid.")
    parser.add_argument("tiles", help="the folder written by python3 -m core terrain")
    parser.add_argument("--port", type=int, default=8000, help="the port (0: any free one; default 8000)")
    parser.add_argument("--cesium", help=f"CesiumJS's Build/Cesium folder (default {default_cesium()})")
    parser.add_argument("--install-cesium", action="store_true",
                        help=f"install cesium@{CESIUM_VERSION} with npm into the --cesium folder first, if missing")
    parser.add_argument("--open", action="store_true",
                        help="also open the page with xdg-open (only when there is a display)")
    args = parser.parse_args(argv)
    if args.install_cesium:
        try:
            args.cesium = install_cesium(args.cesium, log=lambda message: print(message, file=sys.stderr))
        except InstallError as e:
            raise SystemExit(f"serve.py: {e}") from None
    server = make_server(args.tiles, args.cesium, args.port)
    url = f"http://127.0.0.1:{server.server_address[1]}/"
    # The first line on stdout is the address, for scripts that asked for any free port.
    print(url, flush=True)
    if args.open and not open_in_browser(url):
        print("serve.py: no display or no xdg-open: open the address above in a browser", file=sys.stderr, flush=True)
    print("serve.py: serving until Ctrl-C", file=sys.stderr, flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()


if __name__ == "__main__":
    sys.exit(main())
