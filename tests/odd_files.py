# SPDX-License-Identifier: GPL-2.0-or-later
"""Small files for the bad-input tests of the core and of the plugin."""
import numpy as np
from osgeo import gdal, ogr, osr


def tif(path, z, gt=(500000.0, 10.0, 0.0, 4000000.0, 0.0, -10.0), nodata=None, crs=True):
    """A float32 GeoTIFF of z (UTM 10N unless crs=False); returns the path as given."""
    z = np.asarray(z, np.float32)
    ds = gdal.GetDriverByName("GTiff").Create(str(path), z.shape[1], z.shape[0], 1, gdal.GDT_Float32)
    ds.SetGeoTransform(gt)
    if crs:
        srs = osr.SpatialReference()
        srs.ImportFromEPSG(32610)
        ds.SetProjection(srs.ExportToWkt())
    if nodata is not None:
        ds.GetRasterBand(1).SetNoDataValue(nodata)
    ds.GetRasterBand(1).WriteArray(z)
    ds = None
    return path


def vector(path, driver):
    """A one-point vector file written by OGR's `driver`."""
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(32610)
    ds = ogr.GetDriverByName(driver).CreateDataSource(str(path))
    layer = ds.CreateLayer("points", srs, ogr.wkbPoint)
    feature = ogr.Feature(layer.GetLayerDefn())
    feature.SetGeometry(ogr.CreateGeometryFromWkt("POINT (500005 3999995)"))
    layer.CreateFeature(feature)
    ds = None
    return path
