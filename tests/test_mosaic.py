"""A DTM cut into tiles and joined again (a VRT mosaic, or a spec's list of tiles) plans the same mission."""

import numpy as np
import pytest
import rasterio
from rasterio.windows import Window

from conftest import REPO
from nica_mission.errors import TerrainError
from nica_mission.mosaic import mosaic_vrt
from nica_mission.terrain import open_source, open_terrain

WM = f"{REPO}/dtm/white_mountains_nh_srtm3.tif"


def cut(tmp_path, overlap=1):
    """The White Mountains DTM as 2 x 2 tiles sharing ``overlap`` edge rows and columns, as SRTM tiles do."""
    tiles = []
    with rasterio.open(WM) as src:
        prof = src.profile.copy()
        rows, cols = src.height, src.width
        r_mid, c_mid = rows // 2, cols // 2
        for i, (r0, r1) in enumerate(((0, r_mid + overlap), (r_mid, rows))):
            for j, (c0, c1) in enumerate(((0, c_mid + overlap), (c_mid, cols))):
                w = Window(c0, r0, c1 - c0, r1 - r0)
                prof.update(width=c1 - c0, height=r1 - r0, transform=src.transform @ rasterio.Affine.translation(c0, r0), tiled=False)
                prof.pop("blockxsize", None), prof.pop("blockysize", None)
                path = tmp_path / f"tile_{i}{j}.tif"
                with rasterio.open(path, "w", **prof) as dst:
                    dst.write(src.read(1, window=w), 1)
                tiles.append(str(path))
    return tiles


def test_the_mosaic_is_the_raster(tmp_path):
    tiles = cut(tmp_path)
    with open_source(tiles[::-1]) as mosaic, rasterio.open(WM) as src:
        assert mosaic.shape == (src.height, src.width) and mosaic.transform == src.transform
        assert np.array_equal(mosaic.read(), open_terrain(WM).heights_m, equal_nan=True)
        assert mosaic.height_range_m == (open_terrain(WM).min_height_m, open_terrain(WM).max_height_m)
        assert "mosaic of 4 tiles" in mosaic.path


def test_a_mission_across_the_tile_edges_plans_as_on_the_raster(tmp_path):
    from nica_mission.planner import load_terrain_for, plan
    from nica_mission.spec import load_spec

    tiles = cut(tmp_path)
    # 30 x 40: enough for a feasible plan at every seed 0-9 (30 x 25 left one of 20 infeasible, seed 0)
    spec = load_spec(f"{REPO}/missions/white_mountains.toml").replace("planner", population=30, iterations=40)
    # from the south-west tile to the north-east one
    spec = spec.replace("mission", launch=(44.18, -71.44), landing=(44.33, -71.22))
    mosaic = spec.replace("mission", dtm=tuple(tiles))
    a, b = plan(spec, load_terrain_for(spec)), plan(mosaic, load_terrain_for(mosaic))
    assert np.array_equal(a.optimize.x, b.optimize.x) and a.violations == b.violations and a.feasible


def test_a_spec_names_its_tiles(tmp_path):
    from nica_mission.spec import load_spec

    tiles = cut(tmp_path)
    base = open(f"{REPO}/missions/white_mountains.toml").read()
    names = ", ".join(f'"{t.rsplit("/", 1)[1]}"' for t in tiles)
    p = tmp_path / "tiles.toml"
    p.write_text(base.replace('dtm = "../dtm/white_mountains_nh_srtm3.tif"', f"dtm = [{names}]"))
    assert load_spec(p).mission.dtm == tuple(tiles)
    p.write_text(base.replace('dtm = "../dtm/white_mountains_nh_srtm3.tif"', "dtm = []"))
    with pytest.raises(Exception, match="mission.dtm: expected a DTM path or a non-empty list"):
        load_spec(p)


def test_tiles_off_the_grid_are_refused(tmp_path):
    tiles = cut(tmp_path)
    with rasterio.open(tiles[1], "r+") as ds:
        t = ds.transform
        ds.transform = rasterio.Affine(t.a, 0, t.c + 0.3 * t.a, 0, t.e, t.f)
    with pytest.raises(TerrainError, match="not on the grid of"):
        mosaic_vrt(tiles)
    with pytest.raises(TerrainError, match="no such DTM file"):
        mosaic_vrt([tiles[0], str(tmp_path / "missing.tif")])
