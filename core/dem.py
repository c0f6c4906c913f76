# SPDX-License-Identifier: GPL-2.0-or-later
"""Read one band of any raster GDAL opens as a grid of heights.

Posts are the pixel centres of the geotransform. The grid is always returned
north-up (row 0 is the northern edge, columns run east), which is what
Hierarchy's "counter-clockwise on the map" needs.
"""
import math
import operator
import os
from dataclasses import dataclass

import numpy as np
from osgeo import gdal, osr

from .errors import InputError
from .engine.inputs import check_heights, check_memory, check_spacing

_FEET = {"ft", "foot", "feet", "us-ft", "us survey foot", "ftus"}


@dataclass(frozen=True, eq=False)
class Dem:
    """A north-up grid of heights and where its posts are."""

    z: np.ndarray           # (rows, cols) float64; meaningless where not `valid`
    valid: np.ndarray       # (rows, cols) bool: False at nodata, NaN and masked posts
    geotransform: tuple     # GDAL's 6 numbers; gt[1] > 0, gt[5] < 0, gt[2] == gt[4] == 0
    crs_wkt: str            # '' when the raster has no CRS
    spacing: tuple          # (x, y) distance between posts in metres (map units without a CRS)
    geographic: bool        # the CRS is geographic: spacing measured on its ellipsoid
    name: str               # file name, without its folder
    band: int
    nodata: object          # float, or None when the band declares none
    warnings: tuple = ()    # of str, for the user

    @property
    def shape(self):
        return self.z.shape

    def post_xy(self, row, col):
        """Map coordinates of posts (scalars or arrays): the centres of their pixels."""
        return post_xy(self.geotransform, row, col)


def post_xy(geotransform, row, col):
    """Map coordinates of the posts at row, col of a north-up geotransform: the centres of their pixels."""
    gt = geotransform
    return (gt[0] + (np.asarray(col, np.float64) + 0.5) * gt[1],
            gt[3] + (np.asarray(row, np.float64) + 0.5) * gt[5])


def read_dem(path, band=1, window=None, header_only=False):
    """Read `band` of the raster at `path`; raise InputError when it cannot be triangulated.

    window: (row, col, rows, cols) of the north-up grid, to read only that part (a tile): its
    geotransform starts there, its spacing is the whole DEM's, and it may be all nodata.
    header_only: read no heights; z and valid are then zero-stride placeholders of the
    DEM's shape (shape, post_xy and the rest hold)."""
    path = os.fspath(path)
    name = os.path.basename(path.rstrip("/\\")) or path
    ds, message = _quietly(gdal.OpenEx, path, gdal.OF_RASTER | gdal.OF_VERBOSE_ERROR)
    if ds is None:
        # Asked only now: GDAL also opens names that are no files (NETCDF:"f.nc":z, /vsizip/...).
        if not os.path.exists(path):
            raise InputError(f"{path}: no such file: expected the path of a DEM raster")
        vector, _ = _quietly(gdal.OpenEx, path, gdal.OF_VECTOR)
        if vector is not None:
            driver = vector.GetDriver().ShortName
            raise InputError(f"{name} is a vector file ({driver}), not a raster: expected a DEM raster")
        raise InputError(f"{name}: GDAL cannot open it as a raster ({message or 'unknown format'}): "
                         "expected a DEM raster such as GeoTIFF, DTED, SRTM .hgt or ASCII grid")
    rows, cols = ds.RasterYSize, ds.RasterXSize
    try:
        band = operator.index(band)
    except TypeError:
        raise InputError(f"band: expected a whole number, got {band!r}") from None
    if not 1 <= band <= ds.RasterCount:
        raise InputError(f"{name}: band {band} requested, the raster has {ds.RasterCount}")
    if rows < 2 or cols < 2:
        raise InputError(f"{name} is {cols} x {rows} posts: no triangle can be made, "
                         "expected at least 2 rows and 2 columns")
    if window is not None:
        r0, c0, h, w = (int(v) for v in window)
        if not (0 <= r0 and 0 <= c0 and h >= 1 and w >= 1 and r0 + h <= rows and c0 + w <= cols):
            raise InputError(f"{name}: window {tuple(window)}: expected (row, col, rows, cols) inside the "
                             f"{rows} x {cols} grid")
    if not header_only:
        check_memory(*((h, w) if window is not None else (rows, cols)), name)
    rb = ds.GetRasterBand(band)
    if gdal.DataTypeIsComplex(rb.DataType):
        raise InputError(f"{name}: band {band} is complex ({gdal.GetDataTypeName(rb.DataType)}): "
                         "expected real heights")

    warnings = []
    gt = ds.GetGeoTransform(can_return_null=True)
    if gt is None:
        # Row 0 on top, one unit per post: the Hierarchy's own grid coordinates.
        gt = (0.0, 1.0, 0.0, 0.0, 0.0, -1.0)
        warnings.append("no georeferencing: posts are placed 1 map unit apart")
    gt = tuple(float(v) for v in gt)
    if not all(map(math.isfinite, gt)):
        raise InputError(f"{name}: the geotransform is not finite ({', '.join(f'{v:g}' for v in gt)}): "
                         "expected six finite numbers; assign a correct one (gdal_translate -a_ullr or -a_gt)")
    if gt[2] != 0 or gt[4] != 0:
        raise InputError(f"{name} has a rotated geotransform (terms {gt[2]:g}, {gt[4]:g}): expected a "
                         "north-up grid; warp it first (gdalwarp, or QGIS Raster > Projections > Warp)")
    if gt[1] == 0 or gt[5] == 0:
        raise InputError(f"{name}: its geotransform has a zero post spacing ({gt[1]:g}, {gt[5]:g})")

    nodata = rb.GetNoDataValue()
    if header_only:
        z = np.broadcast_to(np.float64(0.0), (rows, cols))
        valid = np.broadcast_to(True, (rows, cols))
    else:
        # The window in the file's own orientation (flipped below as the whole grid is).
        part = ()
        if window is not None:
            part = (c0 if gt[1] > 0 else cols - c0 - w, r0 if gt[5] < 0 else rows - r0 - h, w, h)
        z, valid = _heights(rb, part, name, band, nodata, warnings)
        if window is None and not valid.any():
            raise InputError(f"{name}: every post of band {band} is nodata"
                             + (f" ({nodata:g})" if nodata is not None else "") + ": nothing to triangulate")

    # South-up or east-to-west rasters are flipped so that the Hierarchy's
    # counter-clockwise triangles stay counter-clockwise on the map.
    if gt[5] > 0:
        z, valid = z[::-1], valid[::-1]
        gt = (gt[0], gt[1], 0.0, gt[3] + rows * gt[5], 0.0, -gt[5])
        warnings.append("the raster is south-up: rows were flipped so that row 0 is the northern edge")
    if gt[1] < 0:
        z, valid = z[:, ::-1], valid[:, ::-1]
        gt = (gt[0] + cols * gt[1], -gt[1], 0.0, gt[3], 0.0, gt[5])
        warnings.append("the raster runs east to west: columns were flipped so that column 0 is the western edge")
    if not header_only:
        z, valid = np.ascontiguousarray(z), np.ascontiguousarray(valid)

    crs_wkt = ds.GetProjection() or ""
    srs = None
    if crs_wkt:
        srs = osr.SpatialReference()
        try:
            parsed = srs.ImportFromWkt(crs_wkt) == 0
        except RuntimeError:  # osr exceptions turned on by the host
            parsed = False
        if not parsed:
            srs = None
            warnings.append("the CRS could not be parsed: spacing taken in map units")
    geographic = bool(srs is not None and srs.IsGeographic())
    if srs is None:
        spacing = (gt[1], -gt[5])
        if not crs_wkt:
            warnings.append("no CRS: output will have no CRS"
                            + _looks_like_degrees(gt, rows, cols))
    elif geographic:
        spacing = _geographic_spacing(srs, gt, rows, cols, name)
    else:
        metres = srs.GetLinearUnits() or 1.0
        spacing = (gt[1] * metres, -gt[5] * metres)
    check_spacing(*spacing, name)
    if (rb.GetUnitType() or "").strip().lower() in _FEET:
        warnings.append("heights are in feet: tolerances and errors are in feet too")
    if window is not None:  # the window's own origin; the spacing stays the whole DEM's
        gt = (gt[0] + c0 * gt[1], gt[1], 0.0, gt[3] + r0 * gt[5], 0.0, gt[5])

    return Dem(z=z, valid=valid, geotransform=gt, crs_wkt=crs_wkt, spacing=tuple(map(float, spacing)),
               geographic=geographic, name=name, band=band,
               nodata=None if nodata is None else float(nodata), warnings=tuple(warnings))


def _heights(rb, part, name, band, nodata, warnings):
    """(z float64, valid) of the band, or of `part` (x, y, width, height) of it, as stored."""
    raw, message = _quietly(rb.ReadAsArray, *part)
    if raw is None:
        raise InputError(f"{name}: GDAL could not read band {band} ({message or 'read error'}): "
                         "the file may be truncated or damaged")
    valid = _not_nodata(raw, nodata)
    if nodata is None:
        warnings += _undeclared_voids(raw, name, band)
    if not rb.GetMaskFlags() & (gdal.GMF_ALL_VALID | gdal.GMF_NODATA):
        # An explicit mask band or alpha channel: GDAL already knows which posts are void.
        mask, _ = _quietly(rb.GetMaskBand().ReadAsArray, *part)
        if mask is not None:
            valid &= mask > 0
    z = raw.astype(np.float64)
    del raw
    scale, offset = rb.GetScale(), rb.GetOffset()
    if scale not in (None, 1.0) or offset not in (None, 0.0):
        z *= 1.0 if scale is None else scale
        z += 0.0 if offset is None else offset
    valid &= ~np.isnan(z)
    check_heights(z, valid, f"{name}: band {band}")
    return z, valid


# Posts a side that relief() reads at most: a sample of the whole DEM, the same whatever reads it.
RELIEF_SAMPLE = 1024


@dataclass(frozen=True)
class Relief:
    """The heights' range and how finely they are written, from a sample of the DEM."""

    z_min: float
    z_max: float
    step: float  # the smallest difference between heights: 1 for whole-number bands (times their scale)

    @property
    def height(self):
        return self.z_max - self.z_min


def relief(path, band=1):
    """The DEM's relief from an evenly spread sample of at most RELIEF_SAMPLE posts a side (GDAL's
    nearest-post decimation), valid posts only; read_dem(header_only=True) must have accepted it."""
    ds = gdal.OpenEx(os.fspath(path), gdal.OF_RASTER)
    rb = ds.GetRasterBand(band)
    w, h = min(ds.RasterXSize, RELIEF_SAMPLE), min(ds.RasterYSize, RELIEF_SAMPLE)
    raw, message = _quietly(lambda: rb.ReadAsArray(buf_xsize=w, buf_ysize=h))
    if raw is None:
        raise InputError(f"{os.path.basename(path)}: GDAL could not read band {band} ({message or 'read error'})")
    valid = _not_nodata(raw, rb.GetNoDataValue())
    z = raw.astype(np.float64)
    scale, offset = rb.GetScale() or 1.0, rb.GetOffset() or 0.0
    z = z * scale + offset
    valid &= np.isfinite(z)
    if not valid.any():
        raise InputError(f"{os.path.basename(path)}: every sampled post of band {band} is nodata: expected heights")
    z = z[valid]
    if raw.dtype.kind in "iu":
        step = abs(scale)
    else:  # written finer than centimetres or not, no DEM is that precise
        diffs = np.diff(np.unique(z))
        step = max(float(diffs.min()) if len(diffs) else 0.01, 0.01)
    return Relief(float(z.min()), float(z.max()), step)


def _quietly(fn, *args):
    """Call GDAL without printing and without raising, whatever the host's exception setting."""
    gdal.PushErrorHandler("CPLQuietErrorHandler")
    gdal.ErrorReset()
    try:
        return fn(*args), gdal.GetLastErrorMsg()
    except RuntimeError as e:  # the host (e.g. another plugin) turned gdal.UseExceptions() on
        return None, str(e)
    finally:
        gdal.PopErrorHandler()


def _not_nodata(raw, nodata):
    """Posts that are not the nodata value, compared in the band's own type."""
    if nodata is None:
        return np.ones(raw.shape, bool)
    if math.isnan(nodata):
        return ~np.isnan(raw) if raw.dtype.kind == "f" else np.ones(raw.shape, bool)
    if raw.dtype.kind in "iu":
        info = np.iinfo(raw.dtype)
        if nodata != int(nodata) or not info.min <= nodata <= info.max:
            return np.ones(raw.shape, bool)  # a value the band cannot hold marks nothing
        return raw != raw.dtype.type(int(nodata))
    # A Float32 band holds float32(nodata), which need not equal the double GDAL reports.
    return raw != raw.dtype.type(nodata)


# Values that files commonly use for voids without declaring them: SRTM's and DTED's, ESRI's...
# (±inf, 1e30 and float32's largest are refused as heights outright: inputs.check_heights).
_USUAL_VOIDS = (-32768, -32767, -9999, -99999)


def _undeclared_voids(raw, name, band):
    """A warning for each usual void value the band holds although it declares no nodata."""
    said = []
    for value in _USUAL_VOIDS:
        if raw.dtype.kind in "iu" and not np.iinfo(raw.dtype).min <= value <= np.iinfo(raw.dtype).max:
            continue
        count = int(np.count_nonzero(raw == raw.dtype.type(value)))
        if count:
            said.append(f"{name}: band {band} holds {value:g} at {count} post{'s' if count > 1 else ''} and "
                        "declares no nodata value, so they are taken as heights; if they are voids, declare "
                        f"it (gdal_translate -a_nodata {value:g} IN OUT.tif; in QGIS: Raster > Conversion > "
                        "Translate, 'Assign a specified nodata value') and run on the new file")
    return said


def _geographic_spacing(srs, gt, rows, cols, name):
    """East-west and north-south length of one post at the DEM's centre, on the CRS's ellipsoid."""
    import pyproj  # only geographic DEMs need it

    to_deg = math.degrees(srs.GetAngularUnits() or math.radians(1.0))
    dx, dy = gt[1] * to_deg, -gt[5] * to_deg
    lon = (gt[0] + cols / 2 * gt[1]) * to_deg
    lat = (gt[3] + rows / 2 * gt[5]) * to_deg
    north, south = gt[3] * to_deg, (gt[3] + rows * gt[5]) * to_deg
    if max(abs(north), abs(south)) > 90 + dy:
        raise InputError(f"{name} reaches latitude {max(north, south, key=abs):g} with a geographic CRS: "
                         "expected -90..90; the CRS is probably wrong (assign the right one with "
                         "gdal_translate -a_srs)")
    lat = min(max(lat, -90 + dy / 2), 90 - dy / 2)
    rf = srs.GetInvFlattening()
    a = srs.GetSemiMajor()
    geod = pyproj.Geod(a=a, rf=rf) if rf else pyproj.Geod(a=a, b=a)
    ew = geod.inv(lon - dx / 2, lat, lon + dx / 2, lat)[2]
    ns = geod.inv(lon, lat - dy / 2, lon, lat + dy / 2)[2]
    return ew, ns


def _looks_like_degrees(gt, rows, cols):
    west, north = gt[0], gt[3]
    east, south = gt[0] + cols * gt[1], gt[3] + rows * gt[5]
    if gt[1] < 0.1 and -180 <= west < east <= 360 and -90 <= south < north <= 90:
        return ("; its coordinates look like degrees: if they are, assign a CRS "
                "(gdal_translate -a_srs EPSG:4326 IN OUT.tif) so that post spacing is measured in metres")
    return ""


def filled_heights(grid, posts):
    """Heights for vertices on nodata posts, interpolated from valid posts by GDAL."""
    rows, cols = grid.rows, grid.cols
    ds = gdal.GetDriverByName("MEM").Create("", cols, rows, 2, gdal.GDT_Float64)
    band, mask = ds.GetRasterBand(1), ds.GetRasterBand(2)
    band.WriteArray(np.where(grid.valid, grid.z, 0.0).reshape(rows, cols))
    mask.WriteArray(grid.valid.reshape(rows, cols).astype(np.float64))
    # Reach every post: a domain corner may sit far inside a void.
    gdal.FillNodata(band, mask, max(rows, cols) * 2, 0)
    filled = band.ReadAsArray().ravel()
    return filled[posts]
