"""Output of ``uwfuse simulate``: the mission folder layout and the ROS 2 MCAP, streamed.

Format summary. ``OUT/`` receives, per ``--format``: ``mission.mcap`` (see
:mod:`uwfuse.io.mcap_writer` for topics, message types and metadata records) and/or the
docs/design.md folder layout directly in ``OUT/``: ``camera/NNNNNN.png`` (or ``.jpg``; grayscale
8-bit) with ``camera/times.csv`` (columns ``file, t``; ``file`` relative to ``camera/``, ``t``
float seconds ``%.9f`` since the UNIX epoch, exactly the MCAP ``header.stamp``);
``camera.yaml``; ``sonar/NNNNNN.png`` (or ``.npy``) polar frames with rows = range bins from
``range_min_m`` (row 0) to ``range_max_m`` (last row), evenly spaced, and columns = beams
evenly spaced across ``fov_deg``, column 0 the most port bearing (−fov/2), bearing increasing
to starboard; uint8 (or uint16) intensities; ``sonar/times.csv`` (``file, t``); ``sonar.yaml``;
``ground_truth.csv`` (docs/design.md columns, at the camera frame times; written with the MCAP
alone too); ``depth.csv`` and ``attitude.csv`` of the navigation sensors that are on
(:mod:`uwfuse.io.nav_inputs`; in the MCAP, topics ``/depth/pressure`` and ``/imu/data``);
and always ``scenario.json`` (scenario name, seed, duration, outage windows).
Every file is written under a temporary name and renamed into place when the whole mission
has rendered.

``camera.yaml`` keys (docs/design.md names first, then extras readers may ignore):

- ``fx``, ``fy``, ``cx``, ``cy``: pinhole intrinsics, pixels (``cx``, ``cy`` from the centre
  of the top-left pixel);
- ``distortion``: OpenCV order ``[k1, k2, p1, p2, k3]``;
- ``T_body_sensor``: 4×4 nested list, pose of the camera optical frame (x right, y down,
  z out of the lens) in the body frame (FRD), metres;
- ``width``, ``height``: pixels;
- extras: ``fps``, ``distortion_model`` (``plumb_bob``), ``image_format`` (``png``/``jpg``),
  ``start_time`` (s, first frame).

``sonar.yaml`` keys:

- ``range_min_m``, ``range_max_m``: centre range of the first and last row, m;
- ``fov_deg``: bearing span from the centre of column 0 to the centre of the last column, deg;
- ``T_body_sensor``: 4×4, pose of the sonar frame in the body frame (x along the fan's centre
  beam, including the tilt; y starboard; z down);
- ``n_beams``, ``n_ranges``: image columns and rows;
- ``tilt_deg``: elevation of the fan's centre beam toward the surface (up at ice, down at a
  seafloor), deg, already contained in ``T_body_sensor`` (a pitch of +tilt up / −tilt down);
- ``vertical_aperture_deg``: full vertical beam width, deg;
- extras: ``frequency_hz``, ``sound_speed_mps``, ``dtype`` (``uint8``/``uint16``),
  ``file_format`` (``png``/``npy``), ``surface`` (``ice``/``seafloor``), ``geometry``
  (a sentence stating the convention below).

Sonar geometry convention: a return at slant range r and bearing b comes from a surface point
whose direction in the sonar frame is (cos e cos b, cos e sin b, −sin e) for some elevation e
within ±vertical_aperture/2 of the centre beam (e > 0 up). The sensor does not resolve e, so
the image collapses the vertical aperture, as a real FLS does. Projecting a pixel to the
sonar's horizontal plane as x = r cos b, y = r sin b scales motion by cos e (a few per cent
at tilt 12°); the exact horizontal distance of a point on a level surface at clearance H is
√(r² − H²), and H is visible in every ping as the leading edge of the returns,
H ≈ r_edge · sin(tilt + aperture/2) in the sonar frame.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.errors import OutputExistsError
from uwfuse.io.atomic import write_text
from uwfuse.io.trajectory import Trajectory, write_ground_truth

log = logging.getLogger("uwfuse")

#: Everything the folder layout puts in OUT (the MCAP is ``mission.mcap``).
FOLDER_ENTRIES = (
    "camera", "sonar", "camera.yaml", "sonar.yaml", "ground_truth.csv", "scenario.json",
    "depth.csv", "attitude.csv",
)  # fmt: skip
MCAP_NAME = "mission.mcap"


def format_time(t_ns: int) -> str:
    """Integer ns → exact ``%.9f`` seconds text (no float rounding)."""
    t_ns = int(t_ns)
    return f"{t_ns // 1_000_000_000}.{t_ns % 1_000_000_000:09d}"


def _yaml_dump(data: dict[str, Any]) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def T_list(T: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, float)]


def camera_yaml(cfg) -> dict[str, Any]:
    """The ``camera.yaml`` mapping of a :class:`~uwfuse.sim.config.SimConfig`."""
    from uwfuse.sim.camera import camera_T_body_sensor

    c = cfg.camera
    fx, fy, cx, cy = c.intrinsics()
    return {
        "fx": fx, "fy": fy, "cx": cx, "cy": cy,
        "distortion": [float(v) for v in c.distortion],
        "T_body_sensor": T_list(camera_T_body_sensor(cfg)),
        "width": int(c.width), "height": int(c.height),
        "fps": float(c.fps), "distortion_model": "plumb_bob",
        "image_format": "jpg" if c.encoding == "jpeg" else "png",
        "start_time": float(cfg.start_time_s),
    }  # fmt: skip


SONAR_GEOMETRY_NOTE = (
    "rows: range bins from range_min_m to range_max_m; columns: beams from -fov/2 (port) to "
    "+fov/2 (starboard); sonar frame x along the centre beam (tilted toward the surface by "
    "tilt_deg), y starboard, z down; bearing = atan2(y, x); vertical aperture collapsed"
)


def sonar_yaml(cfg) -> dict[str, Any]:
    """The ``sonar.yaml`` mapping of a :class:`~uwfuse.sim.config.SimConfig`."""
    from uwfuse.sim.sonar import sonar_T_body_sensor

    s = cfg.sonar
    return {
        "range_min_m": float(s.range_min_m), "range_max_m": float(s.range_max_m),
        "fov_deg": float(s.fov_deg), "T_body_sensor": T_list(sonar_T_body_sensor(cfg)),
        "n_beams": int(s.n_beams), "n_ranges": int(s.n_ranges),
        "tilt_deg": float(s.tilt_deg), "vertical_aperture_deg": float(s.vertical_aperture_deg),
        "frequency_hz": float(s.frequency_hz), "sound_speed_mps": float(s.sound_speed_mps),
        "dtype": s.dtype, "file_format": s.file_format, "surface": cfg.surface,
        "geometry": SONAR_GEOMETRY_NOTE,
    }  # fmt: skip


def check_out_dir(out: Path, overwrite: bool) -> None:
    """Refuse an existing non-empty OUT unless ``overwrite``; OUT must not be a file."""
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise OutputExistsError(f"{out}: folder exists and is not empty (use --overwrite)")


class Staging:
    """A temporary folder inside OUT; :meth:`commit` renames its entries into OUT."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.path = Path(tempfile.mkdtemp(prefix=".uwfuse-sim-", dir=self.out))

    def commit(self) -> None:
        for entry in sorted(self.path.iterdir()):
            dst = self.out / entry.name
            if dst.is_dir() and not dst.is_symlink():
                shutil.rmtree(dst)
            elif dst.exists() or dst.is_symlink():
                dst.unlink()
            os.replace(entry, dst)
        self.path.rmdir()

    def abort(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


class FolderMissionWriter:
    """Stream a mission into the docs/design.md folder layout under ``root`` (a staging folder)."""

    def __init__(
        self, root: Path, camera_yaml: dict[str, Any], sonar_yaml: dict[str, Any],
        image_ext: str = "png", sonar_format: str = "png",
    ) -> None:  # fmt: skip
        self.root = Path(root)
        self.cam_dir = self.root / "camera"
        self.son_dir = self.root / "sonar"
        self.cam_dir.mkdir(parents=True, exist_ok=True)
        self.son_dir.mkdir(parents=True, exist_ok=True)
        self.image_ext = image_ext
        self.sonar_format = sonar_format
        self._cam_times = open(self.cam_dir / "times.csv", "w", encoding="utf-8", newline="")
        self._son_times = open(self.son_dir / "times.csv", "w", encoding="utf-8", newline="")
        self._cam_times.write("file,t\n")
        self._son_times.write("file,t\n")
        self.n_camera = 0
        self.n_sonar = 0
        write_text(self.root / "camera.yaml", _yaml_dump(camera_yaml))
        write_text(self.root / "sonar.yaml", _yaml_dump(sonar_yaml))

    def write_camera(self, t_ns: int, encoded: bytes) -> None:
        """One frame, already encoded as png/jpg bytes (see :func:`encode_image`)."""
        name = f"{self.n_camera:06d}.{self.image_ext}"
        with open(self.cam_dir / name, "wb") as fh:
            fh.write(encoded)
        self._cam_times.write(f"{name},{format_time(t_ns)}\n")
        self.n_camera += 1

    def write_sonar(self, t_ns: int, image: np.ndarray) -> None:
        import cv2

        name = f"{self.n_sonar:06d}.{self.sonar_format}"
        if self.sonar_format == "npy":
            np.save(self.son_dir / name, image)
        elif not cv2.imwrite(str(self.son_dir / name), image, [cv2.IMWRITE_PNG_COMPRESSION, 3]):
            raise OSError(f"{self.son_dir / name}: could not write image")  # pragma: no cover
        self._son_times.write(f"{name},{format_time(t_ns)}\n")
        self.n_sonar += 1

    def finish(self, ground_truth: Trajectory, scenario: dict[str, Any]) -> None:
        self._cam_times.close()
        self._son_times.close()
        write_ground_truth(self.root / "ground_truth.csv", ground_truth)
        write_scenario(self.root, scenario)

    def close(self) -> None:
        for fh in (self._cam_times, self._son_times):
            if not fh.closed:
                fh.close()


def encode_image(image: np.ndarray, fmt: str, jpeg_quality: int = 92) -> bytes:
    """Encode a uint8 grayscale image as ``png`` or ``jpeg`` bytes."""
    import cv2

    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    else:
        # the "sub" filter and Huffman coding only: sensor noise defeats LZ77 matching, so
        # this is ~5× faster than zlib level 3 and ~10 % smaller (same pixels)
        params = [
            cv2.IMWRITE_PNG_COMPRESSION,
            1,
            cv2.IMWRITE_PNG_FILTER,
            cv2.IMWRITE_PNG_FILTER_SUB,
        ]
        params += [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]
        ok, buf = cv2.imencode(".png", image, params)
    if not ok:  # pragma: no cover
        raise OSError(f"could not encode image as {fmt}")
    return buf.tobytes()


def write_scenario(root: Path, scenario: dict[str, Any]) -> None:
    """``scenario.json``: name, seed, duration, and the outage windows (float seconds)."""
    write_text(Path(root) / "scenario.json", json.dumps(scenario, indent=2) + "\n")
