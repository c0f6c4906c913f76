# SPDX-License-Identifier: GPL-2.0-or-later
"""The zip: its layout, its metadata, and `make install`."""
import configparser
import re
import subprocess
import zipfile
from pathlib import Path
from urllib.parse import urlparse

from plugin_env import ALGORITHM, QGIS_PROCESS, REPO, enable_plugin, headless_env, make

# plugins.qgis.org refuses an upload without these (its validator's PLUGIN_REQUIRED_METADATA).
REQUIRED_METADATA = ("name", "description", "version", "qgisMinimumVersion", "author", "email", "about",
                     "tracker", "repository")


def names(package):
    with zipfile.ZipFile(package) as archive:
        return archive.namelist()


def files_under(folder):
    """What `make package` copies from `folder`: not caches, not GDAL's .aux.xml side files."""
    return {path.relative_to(folder).as_posix() for path in folder.rglob("*")
            if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc"
            and not path.name.endswith(".aux.xml")}


def test_zip_holds_one_folder_aht(package):
    assert {name.split("/")[0] for name in names(package)} == {"aht"}


def test_zip_holds_the_plugin_the_core_the_resources_and_metadata_only(package):
    files = {name[len("aht/"):] for name in names(package) if not name.endswith("/")}
    expected = (files_under(REPO / "aht_qgis")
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
