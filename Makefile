# SPDX-License-Identifier: GPL-2.0-or-later
# Debian 12: Debian's own Python 3.11 is the one with the qgis, numpy and GDAL bindings.
PYTHON := /usr/bin/python3
# Not the qgis_process wrapper: it adds --noversioncheck, which QGIS 3.22 rejects.
QGIS_PROCESS := qgis_process.bin

BUILD := build
DIST := dist
PACKAGE := $(DIST)/aht.zip
PLUGIN_DIR := $(HOME)/.local/share/QGIS/QGIS3/profiles/default/python/plugins/aht
SAMPLE_DEM := resources/mount_washington_srtm3.tif
DEMO_TOLERANCES := 80,40,20,10

DEB_PACKAGES := qgis python3-qgis qgis-providers python3-gdal gdal-bin python3-numpy python3-shapely python3-dask python3-distributed \
	python3-pyproj python3-fiona python3-pytest python3-hypothesis python3-matplotlib python3-venv python3-flake8 python3-pep8-naming \
	python3-markdown python3-numba python3-pip xvfb xauth chromium
SUDO := $(if $(filter 0,$(shell id -u)),,sudo)

# Headless QGIS: no display, a throwaway profile so runs never touch the user's settings, and no
# DEM.aux.xml statistics file left beside the sample DEM.
DEMO_PROFILE := $(abspath $(BUILD)/demo/profile)
QGIS_ENV := QT_QPA_PLATFORM=offscreen QGIS_CUSTOM_CONFIG_PATH=$(DEMO_PROFILE) GDAL_PAM_ENABLED=NO

.PHONY: deps lint test test-long demo demo-terrain package install bench clean

deps:
	@missing=""; \
	for p in $(DEB_PACKAGES); do \
		dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q '^install ok installed$$' || missing="$$missing $$p"; \
	done; \
	if [ -z "$$missing" ]; then \
		echo "deps: all Debian packages are installed"; \
	else \
		echo "deps: installing$$missing"; \
		$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get update -q < /dev/null && \
		$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q$$missing < /dev/null; \
	fi

lint: deps
	$(PYTHON) -m flake8

# The engine's tests run again on the numpy path (numba, optional, is used where installed).
test: deps lint
	$(PYTHON) -m pytest tests/core
	AHT_NUMBA=0 $(PYTHON) -m pytest -q tests/core/test_engine.py tests/core/test_raster_stats.py tests/core/test_golden.py
	$(PYTHON) -m pytest tests/plugin
	$(PYTHON) -m pytest tests/desktop

test-long: deps
	$(PYTHON) -m pytest tests/core --hypothesis-profile=long
	$(PYTHON) -m pytest tests/plugin

# The plugin zip: one folder aht/ with the plugin code at its top, the core as aht/core,
# the resources, metadata.txt, LICENSE (plugins.qgis.org refuses a zip without it), README.md (the project
# page) and the algorithms' help, built from aht_qgis/help/<name>.md (not shipped, nor its builder, build.py)
# into aht/help/<name>.html (the page the Help button opens) and <name>.short.html (the help panel's text).
# Nothing else: no tests, no caches.
package:
	rm -rf $(BUILD)/aht $(DIST)/*.zip
	mkdir -p $(BUILD)/aht $(DIST)
	cp -R aht_qgis/. $(BUILD)/aht/
	cp -R core $(BUILD)/aht/core
	cp -R resources $(BUILD)/aht/resources
	cp metadata.txt $(BUILD)/aht/
	cp LICENSE README.md $(BUILD)/aht/
	rm -f $(BUILD)/aht/help/*.md $(BUILD)/aht/help/build.py
	$(PYTHON) aht_qgis/help/build.py $(BUILD)/aht/help
	find $(BUILD)/aht \( -name __pycache__ -o -name '*.pyc' -o -name '*.aux.xml' \) -prune -exec rm -rf {} +
	cd $(BUILD) && $(PYTHON) -m zipfile -c $(abspath $(PACKAGE)) aht
	@echo "package: wrote $(PACKAGE)"

# Runs the packaged plugin headless on the sample DEM shipped in resources/.
demo: deps package
	rm -rf $(BUILD)/demo
	mkdir -p $(DEMO_PROFILE)/profiles/default/python/plugins $(DEMO_PROFILE)/profiles/default/QGIS
	$(PYTHON) -m zipfile -e $(PACKAGE) $(DEMO_PROFILE)/profiles/default/python/plugins
	printf '[PythonPlugins]\naht=true\n' > $(DEMO_PROFILE)/profiles/default/QGIS/QGIS3.ini
	$(QGIS_ENV) $(QGIS_PROCESS) run aht:hierarchicaltin -- INPUT=$(abspath $(SAMPLE_DEM)) \
		TOLERANCES=$(DEMO_TOLERANCES) OUTPUT=$(abspath $(BUILD)/demo/mount_washington_tin.gpkg)
	@$(PYTHON) -c 'import sqlite3, sys; con = sqlite3.connect(sys.argv[1]); \
		cur = con.execute("SELECT level, tolerance, n_points, n_triangles, max_error, rmse, met FROM levels ORDER BY level"); \
		print("\n" + "  ".join(f"{d[0]:>11}" for d in cur.description)); \
		[print("  ".join(f"{v:>11.4g}" if isinstance(v, float) else f"{v:>11}" for v in row)) for row in cur]' \
		$(BUILD)/demo/mount_washington_tin.gpkg
	@echo "demo: open $(BUILD)/demo/mount_washington_tin.gpkg in QGIS to see the levels"

# The sample DEM as Cesium terrain in the viewer: a hierarchy made for terrain, its tile pyramid, CesiumJS
# (npm, cached in ~/.cache/aht; the install is serve.py's, the one the viewer's test uses), then the
# viewer's server on 127.0.0.1, until Ctrl-C. No display is needed: it prints the address, and opens it
# only where xdg-open and a display are. DEMO_TERRAIN and DEMO_PORT (0: any free port) may be set.
DEMO_TERRAIN := $(BUILD)/demo-terrain
DEMO_PORT := 8000
demo-terrain: deps
	rm -rf $(DEMO_TERRAIN)
	mkdir -p $(DEMO_TERRAIN)
	GDAL_PAM_ENABLED=NO $(PYTHON) -m core $(SAMPLE_DEM) $(DEMO_TERRAIN)/mount_washington_tin.gpkg \
		--tolerances auto-terrain --quiet
	$(PYTHON) -m core terrain $(DEMO_TERRAIN)/mount_washington_tin.gpkg $(DEMO_TERRAIN)/tiles --workers 0
	$(PYTHON) docs/viewer/serve.py $(DEMO_TERRAIN)/tiles --port $(DEMO_PORT) --install-cesium --open

install: package
	rm -rf $(PLUGIN_DIR)
	mkdir -p $(dir $(PLUGIN_DIR))
	$(PYTHON) -m zipfile -e $(PACKAGE) $(dir $(PLUGIN_DIR))
	@echo "install: installed in $(PLUGIN_DIR); enable it in QGIS under Plugins > Manage and Install Plugins"

bench: deps
	$(PYTHON) bench/run_all.py

clean:
	rm -rf $(BUILD) $(DIST)
	find . -name __pycache__ -prune -exec rm -rf {} +
