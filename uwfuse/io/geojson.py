"""``trajectory.geojson``: a dive's track on the map (RFC 7946), written beside
``trajectory.csv`` when the world frame's origin on Earth is known (``--origin``).

One ``FeatureCollection``: a ``LineString`` feature, the track (positions ``[longitude,
latitude]`` in degrees WGS84, RFC 7946 order, no altitude: depth is in the properties' range
and in trajectory.csv), and a ``Point`` feature, the origin (the ice hole).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from uwfuse.geodesy import Origin, world_to_latlon
from uwfuse.io.atomic import write_text
from uwfuse.io.stamps import ns_to_seconds_text
from uwfuse.io.trajectory import Trajectory

#: decimal places of the coordinates: 1e-8° is 1.1 mm of latitude
DECIMALS = 8


def geojson_path_for(trajectory_path: str | Path) -> Path:
    """``…/trajectory.csv`` → ``…/trajectory.geojson`` beside it (``<stem>.geojson``)."""
    p = Path(trajectory_path)
    return p.with_name(p.stem + ".geojson")


def track_geojson(traj: Trajectory, origin: Origin, name: str = "uwfuse trajectory") -> dict:
    """The GeoJSON ``FeatureCollection`` of ``traj`` placed at ``origin`` (module doc)."""
    lat, lon = world_to_latlon(traj.positions_xyz, origin)
    coords = [
        [round(float(a), DECIMALS), round(float(b), DECIMALS)]
        for a, b in zip(lon, lat, strict=True)
    ]
    if len(coords) == 1:  # a LineString needs two positions
        coords = coords * 2
    z = traj.positions_xyz[:, 2] if len(traj) else np.zeros(0)
    props = {
        "name": name,
        "nodes": len(traj),
        "start_time_s": ns_to_seconds_text(traj.t_ns[0]) if len(traj) else None,
        "end_time_s": ns_to_seconds_text(traj.t_ns[-1]) if len(traj) else None,
        "depth_min_m": float(z.min()) if len(z) else None,
        "depth_max_m": float(z.max()) if len(z) else None,
        "origin": origin.as_dict(),
    }
    lon0 = (origin.lon_deg + 180.0) % 360.0 - 180.0
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": coords},
                "properties": props,
            },
            {
                "type": "Feature",
                "geometry": {
                    "type": "Point",
                    "coordinates": [round(lon0, DECIMALS), round(origin.lat_deg, DECIMALS)],
                },
                "properties": {"name": "origin", "heading_deg": origin.heading_deg},
            },
        ],
    }


def write_geojson(
    path: str | Path, traj: Trajectory, origin: Origin, name: str = "uwfuse trajectory"
) -> None:
    """Atomically write :func:`track_geojson` to ``path``."""
    if len(traj) == 0:
        raise ValueError("an empty trajectory has no track")
    write_text(path, json.dumps(track_geojson(traj, origin, name)) + "\n")
