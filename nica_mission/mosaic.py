"""Several DTM tiles as one raster: a GDAL VRT mosaic, so that a mission crossing tile edges reads one window.

:func:`mosaic_vrt` describes tiles on one grid (same CRS, cell size and alignment, as SRTM, Copernicus GLO-30
or any tiled product are) as the XML of a GDAL virtual raster with one ``SimpleSource`` per tile, what
``gdalbuildvrt`` writes (https://gdal.org/en/stable/drivers/raster/vrt.html). rasterio opens that XML itself as
a dataset name, so no file is written, and GDAL reads from each tile only the blocks a window covers. Tiles
that share their edge rows and columns (SRTM's one-cell overlap) hold the same heights there; where tiles
overlap, the later one in the list is read.
"""

from __future__ import annotations

import math
import os
from xml.sax.saxutils import escape

from .errors import TerrainError

#: how far (in cells) tile origins may sit off the common grid and still be on it (float rounding of bounds)
_ALIGN_TOLERANCE_CELLS = 1e-6


def mosaic_vrt(tiles) -> str:
    """The VRT XML of ``tiles`` (paths of single-band rasters on one grid); :class:`TerrainError` naming the
    tile for a missing or unreadable tile, another CRS, cell size or grid alignment, or a rotated raster."""
    import rasterio
    from rasterio.errors import RasterioIOError

    tiles = [os.path.abspath(os.fspath(t)) for t in tiles]
    if not tiles:
        raise TerrainError("mission.dtm: an empty list of tiles")
    meta = []
    for path in tiles:
        if not os.path.exists(path):
            raise TerrainError(f"{path}: no such DTM file")
        try:
            with rasterio.open(path) as ds:
                if ds.crs is None:
                    raise TerrainError(f"{path}: the DTM has no coordinate reference system")
                meta.append((path, ds.crs, ds.transform, ds.width, ds.height, ds.dtypes[0], ds.nodata,
                             ds.block_shapes[0]))
        except RasterioIOError as exc:
            raise TerrainError(f"{path}: not a readable raster ({str(exc).splitlines()[0]})") from None
    _, crs, t0, *_ = meta[0]
    for path, c, t, *_ in meta:
        if c != crs:
            raise TerrainError(f"{path}: another CRS than {tiles[0]} ({c} against {crs})")
        if abs(t.b) > 1e-12 or abs(t.d) > 1e-12:
            raise TerrainError(f"{path}: rotated rasters are not supported")
        if not (math.isclose(t.a, t0.a, rel_tol=1e-9) and math.isclose(t.e, t0.e, rel_tol=1e-9)):
            raise TerrainError(f"{path}: another cell size than {tiles[0]} ({t.a:g} x {t.e:g} against "
                               f"{t0.a:g} x {t0.e:g})")
    # Column and row of every tile's origin on the common grid (the first tile's), whole numbers.
    offsets = []
    for path, _, t, w, h, *_ in meta:
        col, row = (t.c - t0.c) / t0.a, (t.f - t0.f) / t0.e
        if abs(col - round(col)) > _ALIGN_TOLERANCE_CELLS or abs(row - round(row)) > _ALIGN_TOLERANCE_CELLS:
            raise TerrainError(f"{path}: not on the grid of {tiles[0]} (offset by {col - round(col):+.3f}, "
                               f"{row - round(row):+.3f} cells)")
        offsets.append((int(round(col)), int(round(row))))
    c_min = min(c for c, _ in offsets)
    r_min = min(r for _, r in offsets)
    width = max(c + m[3] for (c, _), m in zip(offsets, meta)) - c_min
    height = max(r + m[4] for (_, r), m in zip(offsets, meta)) - r_min
    left, top = t0.c + c_min * t0.a, t0.f + r_min * t0.e
    dtype = {"int16": "Int16", "uint16": "UInt16", "int32": "Int32", "uint32": "UInt32", "float32": "Float32",
             "float64": "Float64", "uint8": "Byte", "int8": "Int8"}.get(meta[0][5])
    if dtype is None or any(m[5] != meta[0][5] for m in meta):
        raise TerrainError(f"{tiles[0]}: the tiles must share one supported data type "
                           f"({', '.join(sorted({m[5] for m in meta}))})")
    nodata = meta[0][6]
    sources = []
    for (c, r), (path, _, _, w, h, _, nd, (bh, bw)) in zip(offsets, meta):
        sources.append(
            f'    <SimpleSource>\n'
            f'      <SourceFilename relativeToVRT="0">{escape(path)}</SourceFilename>\n'
            f'      <SourceBand>1</SourceBand>\n'
            f'      <SourceProperties RasterXSize="{w}" RasterYSize="{h}" DataType="{dtype}" '
            f'BlockXSize="{bw}" BlockYSize="{bh}"/>\n'
            f'      <SrcRect xOff="0" yOff="0" xSize="{w}" ySize="{h}"/>\n'
            f'      <DstRect xOff="{c - c_min}" yOff="{r - r_min}" xSize="{w}" ySize="{h}"/>\n'
            + (f'      <NODATA>{nd!r}</NODATA>\n' if nd is not None else "")
            + '    </SimpleSource>')
    return (f'<VRTDataset rasterXSize="{width}" rasterYSize="{height}">\n'
            f'  <SRS>{escape(crs.to_wkt())}</SRS>\n'
            f'  <GeoTransform>{left!r}, {t0.a!r}, 0.0, {top!r}, 0.0, {t0.e!r}</GeoTransform>\n'
            f'  <VRTRasterBand dataType="{dtype}" band="1">\n'
            + (f'    <NoDataValue>{nodata!r}</NoDataValue>\n' if nodata is not None else "")
            + "\n".join(sources) + "\n  </VRTRasterBand>\n</VRTDataset>\n")
