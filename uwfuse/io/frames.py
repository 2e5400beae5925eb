"""Small frozen records that flow from the readers to the estimators.

Times are integer nanoseconds (``t_ns``) inside uwfuse; CSV files carry float seconds.
Images are numpy arrays as decoded (no copy beyond what decoding needs).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from uwfuse.errors import StreamNotFoundError
from uwfuse.io.nav_inputs import NavInputs
from uwfuse.io.warnings import Warnings


@dataclass(frozen=True)
class CameraInfo:
    """Camera intrinsics with their distortion model, and the camera mount.

    ``K`` 3×3 (pixels); ``D`` in OpenCV order for ``distortion_model``: ``plumb_bob`` /
    ``rational_polynomial`` (k1, k2, p1, p2[, k3, k4, k5, k6]; ``cv2.undistortPoints``) or
    ``equidistant`` (fisheye k1…k4; ``cv2.fisheye``); ``T_body_sensor`` 4×4: pose of the
    camera optical frame (x right, y down, z out of the lens) in the body (FRD) frame.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    T_body_sensor: np.ndarray
    distortion_model: str = "plumb_bob"
    #: where the mount came from (:class:`uwfuse.io.mounts.Mount`)
    mount_source: str = ""


@dataclass(frozen=True)
class SonarGeometry:
    """Polar sonar image geometry.

    ``ranges_m``: (n_ranges,) slant range of each row, metres, increasing (may be uneven).
    ``bearings_rad``: (n_beams,) horizontal bearing of each column, rad, positive to starboard
    (X-forward/Z-down convention: bearing = atan2(y, x) in the sonar frame).
    ``T_body_sensor``: 4×4 pose of the sonar frame (x along the fan's centre beam, y starboard,
    z down) in the body frame.
    """

    ranges_m: np.ndarray
    bearings_rad: np.ndarray
    T_body_sensor: np.ndarray
    vertical_aperture_rad: float = float(np.radians(20.0))
    #: Set for sonars delivered as a Cartesian fan image instead of a polar one: the fan apex
    #: (col, row) in pixels and the cell size (m/px); forward = up the image, starboard =
    #: right. ``ranges_m`` / ``bearings_rad`` then give the fan's extent only.
    cartesian_origin_px: tuple[float, float] | None = None
    cartesian_m_per_px: float | None = None
    #: ProjectedSonarImage beam-direction convention the pings came in ("x_forward",
    #: "z_forward": :mod:`uwfuse.io.sonar_beams`); "" for other inputs
    beam_convention: str = ""
    #: where the mount came from (:class:`uwfuse.io.mounts.Mount`)
    mount_source: str = ""

    @property
    def is_cartesian(self) -> bool:
        return self.cartesian_m_per_px is not None


@dataclass(frozen=True)
class CameraFrame:
    """One grayscale (or colour) camera frame; ``index`` counts frames from 0 in the stream."""

    index: int
    t_ns: int
    image: np.ndarray


@dataclass(frozen=True)
class SonarFrame:
    """One sonar ping as a polar image: rows = range bins, cols = beams (range-major), or a
    Cartesian fan where ``geometry.is_cartesian``."""

    index: int
    t_ns: int
    image: np.ndarray
    geometry: SonarGeometry


@dataclass(frozen=True)
class StreamInfo:
    """What ``inspect`` reports of one stream (topic or folder)."""

    name: str
    kind: str  # "camera", "camera_info", "sonar", "ground_truth", "tf", "other"
    message_type: str
    count: int
    t_start_ns: int | None
    t_end_ns: int | None
    used: bool = False

    @property
    def rate_hz(self) -> float | None:
        if self.count < 2 or self.t_start_ns is None or self.t_end_ns is None:
            return None
        span = (self.t_end_ns - self.t_start_ns) * 1e-9
        return (self.count - 1) / span if span > 0 else None


def describe_streams(streams: list[StreamInfo], limit: int = 12) -> str:
    """``/odom (nav_msgs/msg/Odometry, 2639 msgs), ...`` for error messages."""
    parts = [f"{s.name} ({s.message_type}, {s.count} msgs)" for s in streams[:limit]]
    if len(streams) > limit:
        parts.append(f"... {len(streams) - limit} more")
    return ", ".join(parts) if parts else "nothing readable"


def no_stream_error(what: str, where: str | Path, streams: list[StreamInfo]) -> StreamNotFoundError:
    """The error for a stream the input lacks, listing what it has."""
    return StreamNotFoundError(
        f"no {what} stream found in {where}; it has: {describe_streams(streams)}"
    )


@dataclass(frozen=True)
class GroundTruth:
    """Ground-truth poses: ``t_ns`` (N,), ``positions_xyz`` (N,3) NED metres,
    ``orientations_rpy`` (N,3) roll, pitch, yaw in rad (body FRD → world NED)."""

    t_ns: np.ndarray
    positions_xyz: np.ndarray
    orientations_rpy: np.ndarray = field(repr=False)


class Source(Protocol):
    """A dive log opened for reading, streaming frame by frame.

    ``camera_topic`` / ``sonar_topic``: the MCAP topics used (None for a folder, or without
    such a stream); ``warnings``: faults met while reading so far."""

    camera_topic: str | None
    sonar_topic: str | None
    warnings: Warnings

    def streams(self) -> list[StreamInfo]: ...

    def has_camera(self) -> bool: ...

    def has_sonar(self) -> bool: ...

    def camera_times(self) -> np.ndarray:
        """(n,) int64 ns of the camera frames, increasing (MCAP: log times)."""
        ...

    def sonar_times(self) -> np.ndarray:
        """(n,) int64 ns of the sonar pings, increasing (MCAP: log times)."""
        ...

    @property
    def first_camera_shape(self) -> tuple[int, int]:
        """(height, width) of the camera stream's first readable frame."""
        ...

    def camera_info(self) -> CameraInfo: ...

    def mount(self, kind: str) -> Any:
        """The ``kind`` ("camera" / "sonar") sensor's :class:`~uwfuse.io.mounts.Mount`."""
        ...

    def sonar_geometry(self) -> SonarGeometry: ...

    def iter_camera(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[CameraFrame]: ...

    def iter_sonar(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[SonarFrame]: ...

    def ground_truth(self) -> GroundTruth | None: ...

    def navigation(self) -> NavInputs:
        """The depth and attitude samples the log holds (:mod:`uwfuse.io.nav_inputs`)."""
        ...
