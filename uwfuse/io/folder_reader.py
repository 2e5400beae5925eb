"""Mission-folder reader (docs/design.md, "Folder input"), streaming one frame at a time.

```
mission/
  camera/      images (png/jpg/tiff/npy) + times.csv (file, t), or one video file
               (mp4/avi/mkv/mov) with times.csv (frame, t) or start_time + fps in camera.yaml
  camera.yaml  fx, fy, cx, cy, distortion, T_body_sensor
  sonar/       polar frames (rows = range bins, cols = beams) or Cartesian fans
               (layout: cartesian in sonar.yaml), png/jpg/tiff/npy, + times.csv (file, t);
               or Blueprint Oculus .raw files (uwfuse.io.oculus)
  sonar.yaml   range_min_m, range_max_m, fov_deg, T_body_sensor
  ground_truth.csv   optional (t, x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg)
  depth.csv, attitude.csv,  optional navigation samples (uwfuse.io.nav_inputs)
  dvl.csv, nav.csv
```
Times in the CSVs are float seconds; records carry integer nanoseconds.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import replace
from functools import cached_property, partial
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.config import InputConfig
from uwfuse.io.folder_times import fps_times, listed_files, read_times, video_frame_times
from uwfuse.io.frames import (
    CameraFrame,
    CameraInfo,
    GroundTruth,
    SonarFrame,
    SonarGeometry,
    StreamInfo,
    no_stream_error,
)
from uwfuse.io.images import OversizedImage, check_pixels, read_image_file, to_gray
from uwfuse.io.mounts import Mount, resolve_mount
from uwfuse.io.nav_inputs import (
    ATTITUDE_FILE,
    DEPTH_FILE,
    DVL_FILE,
    INS_FILE,
    NavInputs,
    read_nav_dir,
)
from uwfuse.io.oculus import OculusStream
from uwfuse.io.sensors import (
    camera_info_from_mapping,
    require_intrinsics,
    sonar_geometry_from_mapping,
)
from uwfuse.io.stamps import offset_ns, seconds_to_ns
from uwfuse.io.warnings import Warnings

__all__ = ["FolderSource", "seconds_to_ns"]

log = logging.getLogger("uwfuse")

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".npy")


def read_yaml(path: Path) -> dict[str, Any] | None:
    import yaml

    if not path.exists():
        return None
    try:
        d = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    except yaml.YAMLError as e:
        why = " ".join(str(e).split())
        raise InputError(f"{path}: not valid YAML: {why}") from None
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise InputError(f"{path}: expected a mapping of keys")
    return d


def _window(t: np.ndarray, start_ns: int | None, end_ns: int | None) -> tuple[int, int]:
    a = 0 if start_ns is None else int(np.searchsorted(t, start_ns, side="left"))
    b = len(t) if end_ns is None else int(np.searchsorted(t, end_ns, side="left"))
    return a, b


def _frame_stream(name: str, kind: str, desc: str, t: np.ndarray) -> StreamInfo:
    """The :class:`StreamInfo` of a stream of frames at times ``t`` (ns): their count, first
    and last time; used when it has a pair of frames."""
    n = len(t)
    return StreamInfo(
        name, kind, desc, n, int(t[0]) if n else None, int(t[-1]) if n else None, used=n > 1
    )


class FolderSource:
    """A mission folder opened for reading (implements :class:`~uwfuse.io.frames.Source`)."""

    #: a folder has no topics
    camera_topic: str | None = None
    sonar_topic: str | None = None

    def __init__(self, root: Path, config: InputConfig):
        self.root = Path(root)
        self.cfg = config
        self._cam_dir = self.root / "camera"
        self._son_dir = self.root / "sonar"
        self._cam_yaml = read_yaml(self.root / "camera.yaml")
        self._son_yaml = read_yaml(self.root / "sonar.yaml")
        self.warnings = Warnings()
        self._mounts: dict[str, Mount] = {}

    def __repr__(self) -> str:
        return f"FolderSource({str(self.root)!r})"

    # -------------------------------------------------------------- camera index
    @cached_property
    def _camera(self) -> tuple[str, list[Path], np.ndarray] | None:
        """(kind 'images'|'video', files, t_ns + ``[input] camera_time_offset_s``) or None
        when there is no camera."""
        cam = self._camera_files
        if cam is None:
            return None
        return cam[0], cam[1], cam[2] + offset_ns(self.cfg.camera_time_offset_s)

    @cached_property
    def _camera_files(self) -> tuple[str, list[Path], np.ndarray] | None:
        d = self._cam_dir
        if not d.is_dir():
            return None
        videos = sorted(p for p in d.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)
        times = d / "times.csv"
        if videos:
            if len(videos) > 1:
                raise InputError(
                    f"{d}: more than one video file ({videos[0].name}, {videos[1].name})"
                )
            video = videos[0]
            n = self._video_count(video)
            if times.exists():
                t = video_frame_times(times, n)
            else:
                t = fps_times(
                    self._cam_yaml or {},
                    n,
                    f"{d}: video {video.name} needs times.csv (frame, t) or start_time + fps "
                    "in camera.yaml",
                    self.root / "camera.yaml",
                )
            return "video", [video], t
        if times.exists():
            files, t = listed_files(d, times, self.warnings, self.cfg)
            return "images", files, t
        files = sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            return None
        t = fps_times(
            self._cam_yaml or {},
            len(files),
            f"{d}: images need times.csv (file, t) or start_time + fps in camera.yaml",
            self.root / "camera.yaml",
        )
        return "images", files, t

    def _video_count(self, video: Path) -> int:
        """Frames in ``video``; its declared frame size is checked against the pixel cap."""
        import cv2

        cap = cv2.VideoCapture(str(video))
        if not cap.isOpened():
            raise InputError(f"{video}: cannot open video")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        cap.release()
        check_pixels(w, h, self.cfg.max_image_pixels, str(video))
        return max(n, 0)

    @cached_property
    def _oculus(self) -> OculusStream | None:
        """The Oculus pings of ``sonar/*.raw``, or None where there are none."""
        raws = sorted(self._son_dir.glob("*.raw")) if self._son_dir.is_dir() else []
        if not raws:
            return None
        read = partial(read_times, warnings=self.warnings, cfg=self.cfg)
        mount = partial(self.mount, "sonar")
        where = self.root / "sonar.yaml"
        return OculusStream(raws, self._son_yaml, self.cfg, read, where, mount, self.warnings)

    def mount(self, kind: str) -> Mount:
        """The ``kind`` ("camera" / "sonar") sensor's mount: the config's, else
        ``camera.yaml`` / ``sonar.yaml`` ``T_body_sensor`` (:mod:`uwfuse.io.mounts`)."""
        if kind not in self._mounts:
            y = (self._cam_yaml if kind == "camera" else self._son_yaml) or {}
            where = f"{self.root / f'{kind}.yaml'}: "
            self._mounts[kind] = resolve_mount(
                kind, self.cfg, y.get("T_body_sensor"), f"{kind}.yaml", where, self.warnings
            )
        return self._mounts[kind]

    @cached_property
    def _sonar(self) -> tuple[list[Path], np.ndarray] | None:
        """(files, t_ns + ``[input] sonar_time_offset_s``) or None when there is no sonar."""
        son = self._sonar_files
        return None if son is None else (son[0], son[1] + offset_ns(self.cfg.sonar_time_offset_s))

    @cached_property
    def _sonar_files(self) -> tuple[list[Path], np.ndarray] | None:
        d = self._son_dir
        if not d.is_dir():
            return None
        if self._oculus is not None:
            return self._oculus.ping_files, self._oculus.t_ns
        times = d / "times.csv"
        if not times.exists():
            if any(p.suffix.lower() in IMAGE_SUFFIXES for p in d.iterdir()):
                raise InputError(f"{d}: sonar frames need times.csv (file, t)")
            return None
        return listed_files(d, times, self.warnings, self.cfg)

    # -------------------------------------------------------------- Source API
    def streams(self) -> list[StreamInfo]:
        out = []
        cam = self._camera
        if cam is not None:
            kind, files, t = cam
            name = "camera/" + (files[0].name if kind == "video" else "")
            desc = f"video ({files[0].suffix[1:]})" if kind == "video" else "image files"
            out.append(_frame_stream(name, "camera", desc, t))
        if self._cam_yaml is not None:
            out.append(
                StreamInfo(
                    "camera.yaml", "camera_info", "yaml", 1, None, None, used=cam is not None
                )
            )
        oc = self._oculus
        son = self._sonar if oc is None or oc.timed else None
        if oc is not None and not oc.timed:  # listed untimed: estimate says what to give
            out.append(StreamInfo("sonar/", "sonar", oc.describe(), len(oc.pings), None, None))
        if son is not None:
            files, t = son
            layout = str((self._son_yaml or {}).get("layout", "polar"))
            ext = files[0].suffix[1:] if files else "-"
            desc = self._oculus.describe() if self._oculus else f"{layout} frames ({ext})"
            out.append(_frame_stream("sonar/", "sonar", desc, t))
        if self._son_yaml is not None:
            out.append(
                StreamInfo("sonar.yaml", "sonar_info", "yaml", 1, None, None, used=son is not None)
            )
        nav = self.navigation()
        for name, kind, rec in (
            (DEPTH_FILE, "depth", nav.depth),
            (ATTITUDE_FILE, "attitude", nav.attitude),
            (DVL_FILE, "dvl", nav.dvl),
            (INS_FILE, "ins", nav.ins),
        ):
            if rec is not None:
                t = rec.t_ns
                out.append(
                    StreamInfo(
                        name,
                        kind,
                        "csv",
                        len(t),
                        int(t[0]) if len(t) else None,
                        int(t[-1]) if len(t) else None,
                        used=len(t) > 0,
                    )  # fmt: skip
                )
        gt = self.root / "ground_truth.csv"
        if gt.exists():
            g = self.ground_truth()
            n = len(g.t_ns) if g is not None else 0
            out.append(
                StreamInfo(
                    "ground_truth.csv",
                    "ground_truth",
                    "csv",
                    n,
                    int(g.t_ns[0]) if g is not None and n else None,
                    int(g.t_ns[-1]) if g is not None and n else None,
                    used=n > 0,
                )
            )
        return out

    def sonar_details(self) -> list[str]:
        """What ``inspect`` adds about a vendor sonar stream (beams, ranges, bit depth, ...)."""
        return self._oculus.details() if self._oculus is not None else []

    def has_camera(self) -> bool:
        return self._camera is not None

    def has_sonar(self) -> bool:
        return self._sonar is not None

    def camera_times(self) -> np.ndarray:
        if self._camera is None:
            raise no_stream_error("camera", self.root, self.streams())
        return self._camera[2]

    def sonar_times(self) -> np.ndarray:
        if self._sonar is None:
            raise no_stream_error("sonar", self.root, self.streams())
        return self._sonar[1]

    @cached_property
    def first_camera_shape(self) -> tuple[int, int]:
        """(height, width) of the first readable camera frame."""
        first = next(self.iter_camera(), None)
        if first is None:
            ex = self.warnings.summary().get("skipped_frames", {}).get("examples", ["-"])
            raise InputError(f"{self._cam_dir}: no readable camera frame (first: {ex[0]})")
        h, w = first.image.shape[:2]
        return h, w

    @cached_property
    def _camera_info(self) -> CameraInfo:
        if self._camera is None:
            raise no_stream_error("camera", self.root, self.streams())
        y = self._cam_yaml
        if y is None or "fx" not in y:
            require_intrinsics(
                self.cfg,
                f"{self.root / 'camera.yaml'}: "
                + ("missing" if y is None else "no fx, fy, cx, cy")
                + " (camera intrinsics)",
            )
        h, w = self.first_camera_shape
        where = f"{self.root / 'camera.yaml'}: "
        return camera_info_from_mapping(y, w, h, self.cfg, self.mount("camera"), where)

    def camera_info(self) -> CameraInfo:
        return self._camera_info

    @cached_property
    def _sonar_geometry(self) -> SonarGeometry:
        if self._sonar is None:
            raise no_stream_error("sonar", self.root, self.streams())
        if self._oculus is not None:
            return self._oculus.geometry
        files, _ = self._sonar
        if not files:
            raise InputError(f"{self._son_dir}: no sonar frames listed")
        img, err = None, None
        for f in files:
            try:
                img = to_gray(read_image_file(f, self.cfg.max_image_pixels))
                break
            except InputError as e:
                err = err or e
        if img is None:
            raise InputError(f"{self._son_dir}: no readable sonar frame (first: {err})")
        if self._son_yaml is None:
            log.warning("%s: no sonar.yaml; using the [input.fan] geometry", self.root)
        m, where = self.mount("sonar"), f"{self.root / 'sonar.yaml'}: "
        return sonar_geometry_from_mapping(self._son_yaml, img.shape[:2], self.cfg, m, where)

    def sonar_geometry(self) -> SonarGeometry:
        return self._sonar_geometry

    def iter_camera(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[CameraFrame]:
        """Grayscale camera frames with ``start_ns ≤ t < end_ns``, one at a time."""
        cam = self._camera
        if cam is None:
            raise no_stream_error("camera", self.root, self.streams())
        kind, files, t = cam
        a, b = _window(t, start_ns, end_ns)
        if kind == "images":
            for i in range(a, b):
                img = self._read_frame(files[i], int(t[i]))
                if img is not None:
                    yield CameraFrame(i, int(t[i]), img)
            return
        import cv2

        cap = cv2.VideoCapture(str(files[0]))
        try:
            if a > 0:
                cap.set(cv2.CAP_PROP_POS_FRAMES, a)
                pos = int(cap.get(cv2.CAP_PROP_POS_FRAMES))
                if pos != a:  # codec without exact seeking: decode forward
                    cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    for _ in range(a):
                        if not cap.grab():
                            return
            for i in range(a, b):
                ok, img = cap.read()
                if not ok:
                    if i < len(t):
                        log.warning("%s: video ended at frame %d of %d", files[0], i, len(t))
                    return
                yield CameraFrame(i, int(t[i]), to_gray(img))
        finally:
            cap.release()

    def iter_sonar(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[SonarFrame]:
        """Sonar frames with ``start_ns ≤ t < end_ns`` (polar or Cartesian as sonar.yaml says)."""
        son = self._sonar
        if son is None:
            raise no_stream_error("sonar", self.root, self.streams())
        files, t = son
        geom = self.sonar_geometry()
        a, b = _window(t, start_ns, end_ns)
        if self._oculus is not None:
            off = offset_ns(self.cfg.sonar_time_offset_s)
            for fr in self._oculus.iter_frames(a, b):
                yield fr if off == 0 else replace(fr, t_ns=fr.t_ns + off)
            return
        for i in range(a, b):
            img = self._read_frame(files[i], int(t[i]))
            if img is None:
                continue
            if not geom.is_cartesian and img.shape != (len(geom.ranges_m), len(geom.bearings_rad)):
                raise InputError(f"{files[i]}: shape {img.shape} differs from the first frame's")
            yield SonarFrame(i, int(t[i]), img, geom)

    def _read_frame(self, path: Path, t_ns: int) -> np.ndarray | None:
        """A frame file as grayscale, or None (warning ``skipped_frames``) if it cannot be
        decoded: the pair around it then bridges the gap (previous → next frame)."""
        try:
            return to_gray(read_image_file(path, self.cfg.max_image_pixels))
        except OversizedImage as e:
            self.warnings.add("oversized_frames", t_ns, f"{e}; frame skipped")
        except InputError as e:
            self.warnings.add("skipped_frames", t_ns, f"{e}; frame skipped")
        return None

    @cached_property
    def _navigation(self) -> NavInputs:
        return read_nav_dir(self.root)

    def navigation(self) -> NavInputs:
        """The folder's ``depth.csv`` / ``attitude.csv`` / ``dvl.csv`` / ``nav.csv`` (None
        where absent)."""
        return self._navigation

    def ground_truth(self) -> GroundTruth | None:
        p = self.root / "ground_truth.csv"
        if not p.exists():
            return None
        from uwfuse.io.trajectory import read_ground_truth

        tr = read_ground_truth(p)
        return GroundTruth(
            np.asarray(tr.t_ns, dtype=np.int64),
            np.asarray(tr.positions_xyz),
            np.asarray(tr.orientations_rpy),
        )
