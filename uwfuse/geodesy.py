"""Where on Earth: world-frame positions (local tangent plane at the dive's origin, the ice
hole) → WGS84 latitude and longitude.

The world frame is a local tangent plane at the origin ``(lat, lon)`` on the WGS84 ellipsoid
(height 0): x along ``heading`` (degrees clockwise from true north; 0: x north, as the NED
world frame of docs/design.md), y 90° clockwise from x, z down along the ellipsoid normal.
A point goes plane → ECEF (Earth-centred, Earth-fixed) → geodetic exactly (no small-area
series), so the only approximation is the plane itself: the ellipsoid falls away from it by
about d²/2R (8 cm at 1 km), which moves the horizontal position by less than 0.1 mm at 1 km
(what pyproj's topocentric conversion does too, to the same precision).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: WGS84 semi-major axis (m) and flattening
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


@dataclass(frozen=True)
class Origin:
    """The world frame's origin: ``lat_deg``, ``lon_deg`` (WGS84) and the ``heading_deg`` of
    its x axis, clockwise from true north."""

    lat_deg: float
    lon_deg: float
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.lat_deg, self.lon_deg, self.heading_deg)):
            raise ValueError("origin: latitude, longitude and heading must be finite")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"origin: latitude {self.lat_deg:g}° is outside −90…90°")
        if not -180.0 <= self.lon_deg <= 360.0:
            raise ValueError(f"origin: longitude {self.lon_deg:g}° is outside −180…360°")

    @classmethod
    def parse(cls, text: str) -> Origin:
        """``"LAT,LON[,HEADING]"`` (degrees) → Origin; ValueError on anything else."""
        parts = [p.strip() for p in text.split(",")]
        if len(parts) not in (2, 3):
            raise ValueError(f"expected LAT,LON[,HEADING] in degrees, got {text!r}")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise ValueError(f"expected LAT,LON[,HEADING] in degrees, got {text!r}") from None
        return cls(*vals)

    def as_dict(self) -> dict[str, float]:
        return {"lat_deg": self.lat_deg, "lon_deg": self.lon_deg, "heading_deg": self.heading_deg}


def _ecef(lat: float, lon: float) -> np.ndarray:
    """ECEF (m) of a point on the ellipsoid (height 0) at ``lat``, ``lon`` rad."""
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
    return np.array(
        [
            n * math.cos(lat) * math.cos(lon),
            n * math.cos(lat) * math.sin(lon),
            n * (1.0 - WGS84_E2) * math.sin(lat),
        ]
    )


def _geodetic(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) ECEF m → (latitude, longitude) rad, iterated to well below 1e-12 rad."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    p = np.hypot(x, y)
    lon = np.arctan2(y, x)
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    for _ in range(8):  # converges quadratically-ish from this start: ~1e-15 rad after 4
        s, c = np.sin(lat), np.cos(lat)
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)
        h = p * c + z * s - n * (1.0 - WGS84_E2 * s * s)  # height, stable at the poles
        lat = np.arctan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
    return lat, lon


def world_to_latlon(xyz_m: np.ndarray, origin: Origin) -> tuple[np.ndarray, np.ndarray]:
    """World-frame positions (N, 3) m (x along the origin's heading, y to its right, z down)
    → (latitude, longitude) degrees WGS84, longitude in [−180, 180)."""
    xyz = np.asarray(xyz_m, dtype=float).reshape(-1, 3)
    h = math.radians(origin.heading_deg)
    north = xyz[:, 0] * math.cos(h) - xyz[:, 1] * math.sin(h)
    east = xyz[:, 0] * math.sin(h) + xyz[:, 1] * math.cos(h)
    lat0, lon0 = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    sl, cl, so, co = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    n_hat = np.array([-sl * co, -sl * so, cl])
    e_hat = np.array([-so, co, 0.0])
    d_hat = np.array([-cl * co, -cl * so, -sl])
    p = _ecef(lat0, lon0) + north[:, None] * n_hat + east[:, None] * e_hat + xyz[:, 2, None] * d_hat
    lat, lon = _geodetic(p)
    lon_deg = (np.degrees(lon) + 180.0) % 360.0 - 180.0
    return np.degrees(lat), lon_deg
