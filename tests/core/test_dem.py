# SPDX-License-Identifier: GPL-2.0-or-later
import math

import numpy as np
import pytest
from osgeo import gdal, ogr, osr

from core import Dem, InputError, read_dem
import data

DEM_DIR = str(data.DEM_DIR)

# MANIFEST.md: shape (rows, cols), void posts, z range, geographic, declared nodata.
FILES = {
    "N44W072.hgt": ((1201, 1201), 0, 115, 1908, True, -32768),
    "N47E011.hgt": ((1201, 1201), 54278, 473, 3461, True, -32768),
    "S17W069.hgt": ((1201, 1201), 13515, 1165, 6058, True, -32768),
    "N45E006.hgt": ((1201, 1201), 32902, 236, 4672, True, -32768),
    "N00E010.hgt": ((1201, 1201), 0, 1, 1005, True, -32768),
    "N00E011.hgt": ((1201, 1201), 0, 105, 1023, True, -32768),
    "n00_e006_3arc_v2.dt1": ((1201, 1201), 4072, -7, 1979, True, -32767),
    "SainteHelens.dem": ((468, 327), 4151, 682, 2543, False, -32767),
    "pysheds_dem.tif": ((359, 367), 0, 147, 298, True, -32768),
    "landlab_SRTMGL3_boulder_frontrange.asc": ((758, 758), 0, 1547, 4320, False, 0),
}


def write_tif(path, array, gt=(500000.0, 10.0, 0.0, 4000000.0, 0.0, -10.0), epsg=32610, nodata=None,
              dtype=gdal.GDT_Float32, options=(), bands=1):
    array = np.asarray(array)
    ds = gdal.GetDriverByName("GTiff").Create(str(path), array.shape[1], array.shape[0], bands, dtype, list(options))
    ds.SetGeoTransform(gt)
    if epsg:
        srs = osr.SpatialReference()
        srs.ImportFromEPSG(epsg)
        ds.SetProjection(srs.ExportToWkt())
    for b in range(1, bands + 1):
        band = ds.GetRasterBand(b)
        if nodata is not None:
            band.SetNoDataValue(nodata)
        band.WriteArray(array)
    return ds


def make_tif(path, array, **kwargs):
    write_tif(path, array, **kwargs)  # the dataset is closed (and written) when dropped
    return str(path)


@pytest.mark.parametrize("name", sorted(FILES))
def test_every_shared_dem_reads(name):
    shape, voids, z_min, z_max, geographic, nodata = FILES[name]
    dem = read_dem(f"{DEM_DIR}/{name}")
    assert isinstance(dem, Dem) and dem.name == name and dem.band == 1
    assert dem.z.shape == dem.valid.shape == shape and dem.z.dtype == np.float64 and dem.valid.dtype == bool
    assert int((~dem.valid).sum()) == voids
    assert (dem.z[dem.valid].min(), dem.z[dem.valid].max()) == (z_min, z_max)
    assert dem.geographic is geographic and dem.nodata == nodata
    gt = dem.geotransform
    assert len(gt) == 6 and gt[1] > 0 and gt[5] < 0 and gt[2] == gt[4] == 0
    assert all(s > 0 for s in dem.spacing)


def test_vrt_mosaic_of_two_tiles(tmp_path):
    vrt = str(tmp_path / "borneo.vrt")
    gdal.BuildVRT(vrt, [f"{DEM_DIR}/borneo/N00E109.hgt", f"{DEM_DIR}/borneo/N00E110.hgt"]).FlushCache()
    dem = read_dem(vrt)
    assert dem.z.shape == (1201, 2401)  # the tiles share their seam column
    west = read_dem(f"{DEM_DIR}/borneo/N00E109.hgt")
    east = read_dem(f"{DEM_DIR}/borneo/N00E110.hgt")
    assert np.array_equal(dem.valid[:, :1201], west.valid) and np.array_equal(dem.valid[:, 1201:], east.valid[:, 1:])
    assert np.array_equal(dem.z[:, :1201][west.valid], west.z[west.valid])
    assert np.array_equal(dem.z[:, 1200:][east.valid], east.z[east.valid])
    assert dem.post_xy(0, 2400) == pytest.approx((111.0, 1.0))
    assert dem.name == "borneo.vrt" and dem.geographic


def test_spacing_of_a_geographic_dem_is_metres_at_its_centre():
    dem = read_dem(f"{DEM_DIR}/N44W072.hgt")
    # 3" at latitude 44.5 on WGS 84: east-west N * cos(lat) * 3", north-south M * 3"
    # (N, M the prime-vertical and meridional radii of curvature).
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    lat = math.radians(44.5)
    n = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    m = a * (1 - e2) / (1 - e2 * math.sin(lat) ** 2) ** 1.5
    step = math.radians(3 / 3600)
    assert dem.spacing == pytest.approx((n * math.cos(lat) * step, m * step), rel=1e-6)
    assert dem.spacing == pytest.approx((66.27, 92.60), abs=0.01)
    assert dem.geographic and dem.crs_wkt and dem.warnings == ()


def test_spacing_of_a_projected_dem_is_its_pixel_size_in_metres(tmp_path):
    dem = read_dem(f"{DEM_DIR}/SainteHelens.dem")
    assert dem.spacing == (30.0, 30.0) and not dem.geographic
    feet = make_tif(tmp_path / "ft.tif", np.ones((3, 3)), epsg=2227, gt=(6e6, 100.0, 0, 2e6, 0, -50.0))  # US ft
    assert read_dem(feet).spacing == pytest.approx((100 * 0.3048006096, 50 * 0.3048006096))


def test_posts_are_pixel_centres():
    dem = read_dem(f"{DEM_DIR}/N44W072.hgt")
    assert dem.post_xy(0, 0) == pytest.approx((-72.0, 45.0), abs=1e-12)
    assert dem.post_xy(1200, 1200) == pytest.approx((-71.0, 44.0), abs=1e-12)
    x, y = dem.post_xy(np.array([0, 600]), np.array([600, 0]))
    assert x == pytest.approx([-71.5, -72.0]) and y == pytest.approx([45.0, 44.5])


def test_dem_without_crs_warns():
    dem = read_dem(f"{DEM_DIR}/landlab_SRTMGL3_boulder_frontrange.asc")
    assert dem.crs_wkt == "" and not dem.geographic
    assert dem.spacing == pytest.approx((0.000833333333, 0.000833333333))
    assert len(dem.warnings) == 1 and dem.warnings[0].startswith("no CRS: output will have no CRS")
    assert "EPSG:4326" in dem.warnings[0]  # its coordinates look like degrees


def test_nodata_nan_and_float32_nodata(tmp_path):
    z = np.array([[1.5, -9999.9, 3.0], [np.nan, 5.0, 6.0]], np.float32)
    dem = read_dem(make_tif(tmp_path / "f.tif", z, nodata=-9999.9))
    assert dem.valid.tolist() == [[True, False, True], [False, True, True]]
    assert dem.z[0, 0] == 1.5 and dem.nodata == pytest.approx(-9999.9)


def test_integer_band_and_scale_offset(tmp_path):
    ds = write_tif(tmp_path / "s.tif", np.array([[10, 20], [30, -1]]), dtype=gdal.GDT_Int16, nodata=-1)
    ds.GetRasterBand(1).SetScale(0.5)
    ds.GetRasterBand(1).SetOffset(100)
    ds = None
    dem = read_dem(tmp_path / "s.tif")
    assert dem.z[dem.valid].tolist() == [105.0, 110.0, 115.0] and not dem.valid[1, 1]


def test_mask_band_marks_voids(tmp_path):
    ds = write_tif(tmp_path / "m.tif", np.arange(6.0).reshape(2, 3))
    ds.CreateMaskBand(gdal.GMF_PER_DATASET)
    ds.GetRasterBand(1).GetMaskBand().WriteArray(np.array([[255, 0, 255], [255, 255, 255]], np.uint8))
    ds = None
    assert read_dem(tmp_path / "m.tif").valid.tolist() == [[True, False, True], [True, True, True]]


def test_south_up_raster_is_flipped_north_up(tmp_path):
    z = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])  # row 0 is the southern edge
    dem = read_dem(make_tif(tmp_path / "s.tif", z, gt=(0.0, 10.0, 0.0, 1000.0, 0.0, 10.0)))
    assert dem.z.tolist() == [[5.0, 6.0], [3.0, 4.0], [1.0, 2.0]]
    assert dem.geotransform == (0.0, 10.0, 0.0, 1030.0, 0.0, -10.0)
    assert dem.post_xy(0, 0) == (5.0, 1025.0)  # the pixel holding 5 is centred there in the file too
    assert any("south-up" in w for w in dem.warnings)


@pytest.mark.parametrize("value", [-3.4028234663852886e38, 1e30, -1e7, np.inf, -np.inf])
def test_absurd_heights_are_an_undeclared_nodata(tmp_path, value):
    z = np.full((3, 4), 100.0, np.float32)
    z[1, 2] = value
    with pytest.raises(InputError, match=r"row 1, column 2.*undeclared|nodata value the file does not declare") as e:
        read_dem(make_tif(tmp_path / "a.tif", z))
    assert "gdal_translate -a_nodata" in str(e.value)
    # Declared, the same value is just a void.
    assert read_dem(make_tif(tmp_path / "b.tif", z, nodata=float(value))).valid.sum() == 11


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_dem(tmp_path / "missing.tif")
    vector = str(tmp_path / "v.geojson")
    ds = ogr.GetDriverByName("GeoJSON").CreateDataSource(vector)
    ds.CreateLayer("v", None, ogr.wkbPoint)
    ds = None
    with pytest.raises(InputError, match=r"is a vector file \(GeoJSON\), not a raster"):
        read_dem(vector)
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(InputError, match="GDAL cannot open it as a raster"):
        read_dem(tmp_path / "notes.txt")
    one = make_tif(tmp_path / "one.tif", np.ones((1, 5)))
    with pytest.raises(InputError, match=r"5 x 1 posts: no triangle can be made"):
        read_dem(one)
    with pytest.raises(InputError, match="band 3 requested, the raster has 1"):
        read_dem(f"{DEM_DIR}/pysheds_dem.tif", band=3)
    with pytest.raises(InputError, match="band 0 requested"):
        read_dem(f"{DEM_DIR}/pysheds_dem.tif", band=0)
    with pytest.raises(InputError, match="rotated geotransform"):
        read_dem(make_tif(tmp_path / "r.tif", np.ones((3, 3)), gt=(0, 10, 2, 0, 2, -10)))
    with pytest.raises(InputError, match="every post of band 1 is nodata"):
        read_dem(make_tif(tmp_path / "n.tif", np.full((3, 3), -5.0), nodata=-5))


def test_second_band(tmp_path):
    ds = write_tif(tmp_path / "two.tif", np.ones((2, 2)), bands=2)
    ds.GetRasterBand(2).WriteArray(np.full((2, 2), 7.0))
    ds = None
    assert read_dem(tmp_path / "two.tif", band=2).z.tolist() == [[7.0, 7.0], [7.0, 7.0]]


@pytest.mark.parametrize("host_exceptions", [False, True])
def test_leaves_gdal_exception_mode_alone(tmp_path, host_exceptions):
    before = gdal.GetUseExceptions()
    if host_exceptions:
        gdal.UseExceptions()
    try:
        (tmp_path / "bad.tif").write_bytes(b"not a tiff")
        with pytest.raises(InputError, match="GDAL cannot open it as a raster .*not recognized"):
            read_dem(tmp_path / "bad.tif")
        truncated = tmp_path / "truncated.tif"
        truncated.write_bytes(open(f"{DEM_DIR}/pysheds_dem.tif", "rb").read()[:150000])
        with pytest.raises(InputError, match="could not read band 1 .*truncated or damaged"):
            read_dem(truncated)
        assert read_dem(f"{DEM_DIR}/pysheds_dem.tif").z.shape == (359, 367)
        assert gdal.GetUseExceptions() == int(host_exceptions)
    finally:
        if host_exceptions and not before:
            gdal.DontUseExceptions()
