// SPDX-License-Identifier: GPL-2.0-or-later
// The aht terrain pyramid in CesiumJS, offline: no Cesium ion, no imagery (a plain globe colour, shaded by
// the tiles' vertex normals under a fixed sun), the terrain from tiles/ (serve.py) with the normals and
// metadata extensions. Query parameters: tiles=URL of the pyramid's folder, lon, lat (degrees) and
// height (metres) of the camera, heading and pitch (degrees).
// window.aht.status says how loading went (also shown top left): the test reads it.
"use strict";

(function () {
  const query = new URLSearchParams(window.location.search);
  const number = (name, fallback) => (query.has(name) ? Number(query.get(name)) : fallback);
  const status = {
    stage: "starting",    // starting, ready (provider made from layer.json), loaded (no tile left to load), failed
    provider: null,       // what layer.json gave the provider
    decoded: {},          // zoom -> tiles CesiumJS parsed into terrain data
    errors: [],           // the provider's errorEvent and any failed tile request
    renderErrors: [],
  };
  const element = document.getElementById("status");
  const show = () => {
    element.textContent = status.stage + "  tiles decoded per zoom " + JSON.stringify(status.decoded) +
      (status.errors.length ? "  errors " + status.errors.length : "");
  };
  window.aht = { status: status, viewer: null };

  async function start() {
    const provider = await Cesium.CesiumTerrainProvider.fromUrl(query.get("tiles") || "tiles/", {
      requestVertexNormals: true,
      requestMetadata: true,
    });
    provider.errorEvent.addEventListener((error) => {
      status.errors.push({ x: error.x, y: error.y, level: error.level, message: String(error.message) });
    });
    // Count the tiles that CesiumJS decoded (its quantized-mesh parser runs when the request resolves),
    // and record those that failed, per zoom.
    const request = provider.requestTileGeometry.bind(provider);
    provider.requestTileGeometry = function (x, y, level, req) {
      const promise = request(x, y, level, req);
      if (!promise) {
        return promise;  // throttled: CesiumJS asks again later
      }
      return promise.then((data) => {
        if (!(data instanceof Cesium.QuantizedMeshTerrainData)) {
          status.errors.push({ x: x, y: y, level: level, message: "not quantized-mesh data" });
        } else {
          status.decoded[level] = (status.decoded[level] || 0) + 1;
        }
        show();
        return data;
      }, (error) => {
        status.errors.push({ x: x, y: y, level: level, message: String(error) });
        show();
        throw error;
      });
    };
    status.provider = {
      hasVertexNormals: provider.hasVertexNormals,
      hasMetadata: provider.hasMetadata,
      rectangle: [provider.tilingScheme.rectangle.west, provider.tilingScheme.rectangle.south,
                  provider.tilingScheme.rectangle.east, provider.tilingScheme.rectangle.north]
        .map(Cesium.Math.toDegrees),
      credit: provider.credit ? provider.credit.html : null,
    };
    status.stage = "ready";
    show();

    const viewer = new Cesium.Viewer("viewer", {
      terrainProvider: provider,
      baseLayer: false,  // no imagery at all: nothing online
      baseLayerPicker: false,
      geocoder: false,
      homeButton: false,
      sceneModePicker: false,
      navigationHelpButton: false,
      animation: false,
      timeline: false,
      fullscreenButton: false,
      infoBox: false,
      selectionIndicator: false,
      // So that the canvas can be read back (a screenshot) after a frame.
      contextOptions: { webgl: { preserveDrawingBuffer: true } },
    });
    window.aht.viewer = viewer;
    viewer.scene.renderError.addEventListener((scene, error) => {
      status.renderErrors.push(String(error));
      status.stage = "failed";
      show();
    });
    const globe = viewer.scene.globe;
    globe.baseColor = Cesium.Color.fromCssColorString("#c8bfa8");
    globe.enableLighting = true;  // shading from the tiles' octvertexnormals: the relief is seen without imagery
    globe.dynamicAtmosphereLighting = false;
    globe.showGroundAtmosphere = false;
    globe.depthTestAgainstTerrain = true;
    // A fixed, low sun (early morning in New Hampshire), so that the slopes shade and every run alike.
    viewer.clock.currentTime = Cesium.JulianDate.fromIso8601("2024-06-21T11:30:00Z");
    viewer.clock.shouldAnimate = false;
    // South-west of Mount Washington (44.27 N, 71.30 W), looking north-east over the Presidential Range.
    viewer.camera.setView({
      destination: Cesium.Cartesian3.fromDegrees(number("lon", -71.40), number("lat", 44.17), number("height", 6500)),
      orientation: {
        heading: Cesium.Math.toRadians(number("heading", 40)),
        pitch: Cesium.Math.toRadians(number("pitch", -24)),
        roll: 0,
      },
    });
    // Loaded: the globe has no tile left to load for this view, a few frames in a row.
    let quiet = 0;
    viewer.scene.postRender.addEventListener(() => {
      if (status.stage !== "ready") {
        return;
      }
      quiet = globe.tilesLoaded ? quiet + 1 : 0;
      if (quiet >= 10) {
        status.stage = "loaded";
        show();
      }
    });
  }

  start().catch((error) => {
    status.stage = "failed";
    status.errors.push({ message: String(error && error.stack ? error.stack : error) });
    show();
  });
})();
