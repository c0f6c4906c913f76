# SPDX-License-Identifier: GPL-2.0-or-later
"""Serve the terrain viewer (this folder), CesiumJS and a tile pyramid on 127.0.0.1.

    /usr/bin/python3 docs/viewer/serve.py TILES [--port 8000] [--cesium DIR]

then open http://127.0.0.1:8000/ . TILES is a folder written by `python3 -m core terrain`. CesiumJS is
npm's `cesium` package, installed once with

    npm install --prefix ~/.cache/aht/cesium-1.148.0 cesium@1.148.0

(outside the repository, where `make lint` would read it); --cesium names another Build/Cesium folder.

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
import sys
import urllib.parse

CESIUM_VERSION = "1.148.0"
HERE = os.path.dirname(os.path.abspath(__file__))


def default_cesium():
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(cache, "aht", f"cesium-{CESIUM_VERSION}", "node_modules", "cesium", "Build", "Cesium")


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
    args = parser.parse_args(argv)
    server = make_server(args.tiles, args.cesium, args.port)
    # The first line on stdout is the address, for scripts that asked for any free port.
    print(f"http://127.0.0.1:{server.server_address[1]}/", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()


if __name__ == "__main__":
    sys.exit(main())
