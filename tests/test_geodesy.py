"""Where on Earth: world-frame positions → WGS84 latitude/longitude, and ``--origin`` on
``fuse`` (trajectory.csv columns, trajectory.geojson)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from uwfuse.cli.main import cli
from uwfuse.geodesy import WGS84_A, WGS84_F, Origin, world_to_latlon
from uwfuse.io.trajectory import LATLON_COLUMNS, TRAJECTORY_COLUMNS


def meridian_arc_m(lat_deg: float) -> float:
    """Distance (m) along the WGS84 meridian from the equator to ``lat_deg``: Helmert's
    series in the third flattening n (error ≪ 1 mm), independent of uwfuse.geodesy."""
    n = WGS84_F / (2.0 - WGS84_F)
    p = math.radians(lat_deg)
    return (WGS84_A / (1.0 + n)) * (
        (1.0 + n**2 / 4.0 + n**4 / 64.0) * p
        - 1.5 * (n - n**3 / 8.0) * math.sin(2 * p)
        + 15.0 / 16.0 * (n**2 - n**4 / 4.0) * math.sin(4 * p)
        - 35.0 / 48.0 * n**3 * math.sin(6 * p)
        + 315.0 / 512.0 * n**4 * math.sin(8 * p)
    )


def test_one_km_north_at_75_south_is_one_km_of_meridian():
    """1 km north of 75°S, 0°E: the meridian arc to the new latitude is 1000 m (to 1 mm:
    the tangent plane departs from the ellipsoid by d³/R² ≈ 0.03 mm here); and a degree of
    latitude there is the published 111.618 km."""
    lat, lon = world_to_latlon(np.array([[1000.0, 0.0, 0.0]]), Origin(-75.0, 0.0))
    assert lon[0] == pytest.approx(0.0, abs=1e-12)
    assert meridian_arc_m(lat[0]) - meridian_arc_m(-75.0) == pytest.approx(1000.0, abs=1e-3)
    assert (lat[0] + 75.0) * 111_618.0 == pytest.approx(1000.0, abs=0.01)


def test_one_km_east_at_75_south_is_a_published_degree_of_longitude():
    """A degree of longitude at 75° is 28.903 km (π/180 · N cos φ); 1 km east lands there
    (within the table's rounding), and the tangent plane rises off the parallel toward the
    equator by d² tan φ / 2N ≈ 0.29 m."""
    lat, lon = world_to_latlon(np.array([[0.0, 1000.0, 0.0]]), Origin(-75.0, 10.0))
    assert (lon[0] - 10.0) * 28_903.0 == pytest.approx(1000.0, abs=0.05)
    north_m = (lat[0] + 75.0) * 111_618.0
    assert north_m == pytest.approx(
        1000.0**2 * math.tan(math.radians(75.0)) / (2 * 6.39e6), abs=0.01
    )


def test_heading_turns_the_world_x_axis_and_depth_stays_put():
    o = Origin(-77.5, 166.7, 90.0)  # world x points east
    lat_x, lon_x = world_to_latlon(np.array([[500.0, 0.0, 0.0]]), o)
    lat_e, lon_e = world_to_latlon(np.array([[0.0, 500.0, 0.0]]), Origin(-77.5, 166.7))
    np.testing.assert_allclose([lat_x[0], lon_x[0]], [lat_e[0], lon_e[0]], atol=1e-12)
    lat_y, _ = world_to_latlon(np.array([[0.0, 500.0, 0.0]]), o)  # world y points south
    assert lat_y[0] < -77.5
    # straight down the ellipsoid normal: the same latitude and longitude at any depth
    lat_d, lon_d = world_to_latlon(np.array([[0.0, 0.0, 300.0]]), Origin(-77.5, 166.7))
    np.testing.assert_allclose([lat_d[0], lon_d[0]], [-77.5, 166.7], atol=1e-12)
    # longitudes wrap to [−180, 180)
    _, lon_w = world_to_latlon(np.array([[0.0, 1000.0, 0.0]]), Origin(0.0, 179.999))
    assert -180.0 <= lon_w[0] < -179.99


@pytest.mark.parametrize("text", ["-75", "-75,1,2,3", "x,1", "-95,0", "0,400", "nan,0"])
def test_bad_origins_are_refused(text):
    with pytest.raises(ValueError):
        Origin.parse(text)


def test_fuse_origin_writes_latlon_columns_and_geojson(tmp_path):
    from uwfuse.fuse.synthetic import constant_motion, fig8_inliers
    from uwfuse.io.estimates import write_camera_estimates, write_sonar_estimates

    son_in, cam_in = fig8_inliers(10, good=300)
    s, c = constant_motion(son_in, cam_in, dt=0.5)
    d = tmp_path / "est"
    write_sonar_estimates(d / "sonar_estimates.csv", s)
    write_camera_estimates(d / "camera_estimates.csv", c)
    out = tmp_path / "t.csv"
    r = CliRunner().invoke(cli, ["fuse", str(d), "-o", str(out), "--origin", "-75,20,30"])
    assert r.exit_code == 0, r.output
    df = pd.read_csv(out)
    assert list(df.columns) == list(TRAJECTORY_COLUMNS) + list(LATLON_COLUMNS)
    lat, lon = world_to_latlon(df[["x_m", "y_m", "z_m"]].to_numpy(), Origin(-75, 20, 30))
    np.testing.assert_allclose(df["latitude_deg"], lat, atol=1e-9)
    np.testing.assert_allclose(df["longitude_deg"], lon, atol=1e-9)
    # 10 steps of 0.1 m along x at heading 30°: 1 m, north 0.866 m and east 0.5 m
    assert (df["latitude_deg"].iloc[-1] + 75.0) * 111_618.0 == pytest.approx(0.866, abs=0.01)
    assert (df["longitude_deg"].iloc[-1] - 20.0) * 28_903.0 == pytest.approx(0.5, abs=0.01)
    gj = json.loads(out.with_suffix(".geojson").read_text())
    assert gj["type"] == "FeatureCollection"
    track, origin = gj["features"]
    assert track["geometry"]["type"] == "LineString"
    coords = np.array(track["geometry"]["coordinates"])  # RFC 7946: [longitude, latitude]
    assert coords.shape == (len(df), 2)
    np.testing.assert_allclose(coords[:, 0], df["longitude_deg"], atol=1e-8)
    np.testing.assert_allclose(coords[:, 1], df["latitude_deg"], atol=1e-8)
    assert origin["geometry"] == {"type": "Point", "coordinates": [20.0, -75.0]}
    # without --origin: no columns, no track; a bad one is a usage error
    r = CliRunner().invoke(cli, ["fuse", str(d), "-o", str(tmp_path / "u.csv")])
    assert list(pd.read_csv(tmp_path / "u.csv").columns) == list(TRAJECTORY_COLUMNS)
    assert not (tmp_path / "u.geojson").exists()
    r = CliRunner().invoke(cli, ["fuse", str(d), "-o", str(tmp_path / "v.csv"), "--origin", "1"])
    assert r.exit_code == 2 and "--origin" in r.output
