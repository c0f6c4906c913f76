# SPDX-License-Identifier: GPL-2.0-or-later
"""The zip: its layout, its metadata, and `make install`."""
import configparser
import html
import json
import re
import subprocess
import zipfile
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

from plugin_env import ALGORITHM, QGIS_PROCESS, REPO, enable_plugin, headless_env, make

# plugins.qgis.org refuses an upload without these (its validator's PLUGIN_REQUIRED_METADATA).
REQUIRED_METADATA = ("name", "description", "version", "qgisMinimumVersion", "author", "email", "about",
                     "tracker", "repository")


def names(package):
    with zipfile.ZipFile(package) as archive:
        return archive.namelist()


# The algorithms' help: one Markdown source each, built by `make package` into the page and the short help.
HELP_SOURCES = sorted((REPO / "aht_qgis" / "help").glob("*.md"))
HELP_BUILT = {f"help/{source.stem}{suffix}" for source in HELP_SOURCES for suffix in (".html", ".short.html")}
# The help panel's text: about two screens of the Processing dialog's help panel (some 45 characters a line,
# 30 lines a screen).
SHORT_HELP_CHARACTERS = 2700


def files_under(folder):
    """What `make package` copies from `folder`: not caches, not GDAL's .aux.xml side files."""
    return {path.relative_to(folder).as_posix() for path in folder.rglob("*")
            if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc"
            and not path.name.endswith(".aux.xml")}


def test_zip_holds_one_folder_aht(package):
    assert {name.split("/")[0] for name in names(package)} == {"aht"}


def test_zip_holds_the_plugin_the_core_the_resources_and_metadata_only(package):
    files = {name[len("aht/"):] for name in names(package) if not name.endswith("/")}
    # The help's sources and builder stay out; the pages built from them go in.
    plugin = {name for name in files_under(REPO / "aht_qgis")
              if not (name.startswith("help/") and (name.endswith(".md") or name == "help/build.py"))}
    expected = (plugin | HELP_BUILT
                | {f"core/{name}" for name in files_under(REPO / "core")}
                | {f"resources/{name}" for name in files_under(REPO / "resources")}
                | {"metadata.txt", "LICENSE", "README.md"})
    assert files == expected
    assert "__init__.py" in files and "core/__init__.py" in files
    assert not [name for name in names(package) if "__pycache__" in name or name.endswith(".pyc")
                or name.startswith("aht/tests")]


def test_plugin_entry_point_is_at_the_top_of_the_folder(package):
    with zipfile.ZipFile(package) as archive:
        init = archive.read("aht/__init__.py").decode()
    assert re.search(r"^def classFactory\(iface\):", init, re.MULTILINE)


def test_metadata_has_what_the_plugin_repository_requires(package):
    with zipfile.ZipFile(package) as archive:
        parser = configparser.ConfigParser(interpolation=None)
        parser.optionxform = str  # keys are case-sensitive, as QGIS and the repository read them
        parser.read_string(archive.read("aht/metadata.txt").decode("utf-8"))
        general = parser["general"]
        assert not [key for key in REQUIRED_METADATA if not general.get(key, "").strip()]
        assert general["qgisMinimumVersion"] == "3.22"
        assert general["hasProcessingProvider"] == "yes"
        assert general["category"] == "Raster"  # one of QGIS's: Raster, Vector, Database, Mesh, Web
        assert f"aht/{general['icon']}" in archive.namelist()
        for key in ("homepage", "tracker", "repository"):
            url = urlparse(general[key])
            assert url.scheme in ("http", "https") and url.netloc, f"{key}: {general[key]}"
        assert "/" not in general["author"]  # the repository refuses slashes in the author


def test_plugin_code_never_uses_iface():
    # qgis_process passes no interface: nothing reachable from classFactory/initProcessing may use it.
    for source in [*(REPO / "aht_qgis").rglob("*.py"), *(REPO / "core").rglob("*.py")]:
        assert "iface." not in source.read_text(), source.relative_to(REPO).as_posix()


def test_make_install_puts_the_plugin_in_the_user_profile(tmp_path):
    installed = make("install", f"HOME={tmp_path}", f"BUILD={tmp_path / 'build'}", f"DIST={tmp_path / 'dist'}")
    assert installed.returncode == 0, installed.stdout + installed.stderr
    config = tmp_path / ".local" / "share" / "QGIS" / "QGIS3"
    plugin = config / "profiles" / "default" / "python" / "plugins" / "aht"
    assert (plugin / "__init__.py").is_file() and (plugin / "core" / "__init__.py").is_file()
    enable_plugin(config)
    listed = subprocess.run([QGIS_PROCESS, "list"], capture_output=True, text=True, timeout=300,
                            env=headless_env(config), stdin=subprocess.DEVNULL)
    assert ALGORITHM in listed.stdout, listed.stdout + listed.stderr


def test_package_is_rebuilt_from_scratch(package, tmp_path):
    # A stale file in the build folder must not reach the zip.
    build = Path(tmp_path / "build")
    (build / "aht").mkdir(parents=True)
    (build / "aht" / "stale.py").write_text("")
    built = make("package", f"BUILD={build}", f"DIST={tmp_path / 'dist'}")
    assert built.returncode == 0, built.stdout + built.stderr
    assert "aht/stale.py" not in names(tmp_path / "dist" / "aht.zip")


# Each algorithm as the installed plugin gives it to QGIS: its help URL, its short help, its parameters.
DESCRIBE = """
import json, os, sys
from qgis.core import QgsApplication
app = QgsApplication([], False)
app.initQgis()
import aht
plugin = aht.classFactory(None)
plugin.initProcessing()
print(json.dumps([{"name": a.name(), "display_name": a.displayName(), "help_url": a.helpUrl(),
                   "short_help": a.shortHelpString(),
                   "parameters": [[p.name(), p.description()] for p in a.parameterDefinitions()],
                   "outputs": [[o.name(), o.description()] for o in a.outputDefinitions()]}
                  for a in QgsApplication.processingRegistry().providerById("aht").algorithms()]))
sys.stdout.flush()
os._exit(0)  # past QGIS's teardown, which may crash at exit with objects still alive
"""


@pytest.fixture(scope="module")
def algorithms(profile):
    plugins = profile / "profiles" / "default" / "python" / "plugins"
    done = subprocess.run(["/usr/bin/python3", "-c", DESCRIBE], capture_output=True, text=True, timeout=300,
                          env=headless_env(profile, PYTHONPATH=str(plugins)), stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stdout + done.stderr
    described = json.loads(done.stdout.strip().splitlines()[-1])
    return {algorithm["name"]: dict(algorithm, plugins=plugins) for algorithm in described}


def text_of(page):
    """What a reader sees of an HTML page: no tags, entities decoded, white space as single spaces."""
    return " ".join(html.unescape(re.sub(r"<[^>]+>", "", page)).split())


def test_every_algorithm_has_a_help_source(algorithms):
    assert sorted(algorithms) == sorted(source.stem for source in HELP_SOURCES)
    assert len(algorithms) == 5


@pytest.mark.parametrize("name", [source.stem for source in HELP_SOURCES])
def test_help_url_opens_the_algorithm_page_in_the_installed_plugin_naming_every_parameter(algorithms, name):
    algorithm = algorithms[name]
    url = urlparse(algorithm["help_url"])
    assert url.scheme == "file", algorithm["help_url"]
    page_path = Path(unquote(url.path))
    assert page_path == algorithm["plugins"] / "aht" / "help" / f"{name}.html"
    page = page_path.read_text(encoding="utf-8")
    assert f"<title>{html.escape(algorithm['display_name'], quote=False)} (aht:{name})</title>" in page
    text = text_of(page)
    # Every parameter and output by its label in the dialog and its name for qgis_process and Python.
    for parameter, description in algorithm["parameters"] + algorithm["outputs"]:
        assert f"{description} ({parameter})" in text, (parameter, description)


@pytest.mark.parametrize("name", [source.stem for source in HELP_SOURCES])
def test_short_help_fits_the_help_panel_and_links_to_the_page(algorithms, name):
    algorithm = algorithms[name]
    short = algorithm["short_help"]
    assert f'<a href="{algorithm["help_url"]}">' in short
    assert 300 < len(text_of(short)) <= SHORT_HELP_CHARACTERS, len(text_of(short))
    # The dialog's panel breaks the line at every newline, mid-sentence in a source wrapped at 110 columns.
    assert "\n" not in short
    # A part of the page, from the same source.
    page = Path(unquote(urlparse(algorithm["help_url"]).path)).read_text(encoding="utf-8")
    first = text_of(short.split("</p>")[0])
    assert first in text_of(page)


def test_metadata_names_every_algorithm(package, algorithms):
    with zipfile.ZipFile(package) as archive:
        parser = configparser.ConfigParser(interpolation=None)
        parser.read_string(archive.read("aht/metadata.txt").decode("utf-8"))
    about, changelog = parser["general"]["about"], parser["general"]["changelog"]
    for name, algorithm in algorithms.items():
        assert f'"{algorithm["display_name"]}" (aht:{name}' in about, name
        assert f"aht:{name} ({algorithm['display_name']})" in changelog, name
