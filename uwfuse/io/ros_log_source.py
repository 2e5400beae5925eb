"""A ROS log's topics as a :class:`~uwfuse.io.frames.Source`: the stream logic shared by the
MCAP and the bag readers (:mod:`uwfuse.io.mcap_reader`, :mod:`uwfuse.io.bag_reader`).

Topics are found by message type (payloads decoded in :mod:`uwfuse.io.ros_messages`):

- camera: ``sensor_msgs/msg/Image`` or ``sensor_msgs/msg/CompressedImage``; intrinsics from
  ``sensor_msgs/msg/CameraInfo`` (K, D, plumb_bob); an Image topic whose name contains "sonar"
  is taken as a sonar.
- sonar: ``marine_acoustic_msgs/msg/ProjectedSonarImage``, or a Cartesian fan
  ``sensor_msgs/msg/Image`` (BlueView ``image_mono``, mono16) with the geometry of the
  ``[input.fan]`` config / the log's sonar description.
- ground truth: ``geometry_msgs/msg/PoseStamped`` (body FRD in world NED).
- navigation (optional, :mod:`uwfuse.io.nav_messages`): depth from
  ``sensor_msgs/msg/FluidPressure``, attitude from ``sensor_msgs/msg/Imu``, DVL velocity
  from ``geometry_msgs/msg/TwistWithCovarianceStamped`` or ``marine_acoustic_msgs/msg/Dvl``
  (its axes from the transform trees), the INS solution from
  ``nav_msgs/msg/Odometry``; of several
  topics of one kind, the one with the most messages.

Frame times: ``header.stamp``, or the log time where the stamp is zero. Mounts: config, the
log's sensor descriptions, ``/tf_static``, ``/tf`` (:mod:`uwfuse.io.mcap_mounts`). What else
the messages lack from those descriptions (:meth:`RosLogSource._sensor_keys`: keys as
camera.yaml / sonar.yaml), else the ``[input]`` config. Frames are yielded in
header-stamp order with outliers, duplicates and late stamps dropped and counted
(:mod:`uwfuse.io.stamps`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.config import InputConfig
from uwfuse.io.frames import (
    CameraFrame,
    CameraInfo,
    GroundTruth,
    SonarFrame,
    SonarGeometry,
    no_stream_error,
)
from uwfuse.io.images import OversizedImage
from uwfuse.io.mcap_channels import McapChannels
from uwfuse.io.mcap_mounts import McapMounts
from uwfuse.io.mounts import Mount
from uwfuse.io.nav_inputs import NavInputs
from uwfuse.io.ros_messages import (
    CAMERA_INFO,
    COMPRESSED,
    IMAGE,
    MALFORMED,
    SONAR,
    BadFrame,
    SonarPing,
    camera_info_values,
    decode_compressed,
    decode_image,
    decode_sonar,
    ground_truth_from_poses,
    stamp_ns,
)
from uwfuse.io.sensors import (
    camera_info_from_mapping,
    number,
    require_intrinsics,
    sonar_geometry_from_mapping,
)
from uwfuse.io.sonar_beams import rescaled_ranges, tilted_mount
from uwfuse.io.stamps import in_stamp_order, offset_ns, outlier_fence, unshifted_window
from uwfuse.io.warnings import Warnings

log = logging.getLogger("uwfuse")


#: ``inspect`` decodes at most this many pings of a sonar topic to see its beam convention
INSPECT_PINGS = 10


class RosLogSource(McapChannels):
    """The topics of a ROS log as a :class:`~uwfuse.io.frames.Source`.

    Subclasses open the log and set what :class:`~uwfuse.io.mcap_channels.McapChannels`
    needs, and implement :meth:`_iter_raw` (decoded messages of a
    topic in log-time order) and :meth:`_sensor_keys`."""

    def __init__(self, path: Path, config: InputConfig):
        self.path = Path(path)
        self.cfg = config
        self.warnings = Warnings()
        #: None until the topics are chosen (streams() marks the used ones from then on)
        self.camera_topic: str | None = None
        self.sonar_topic: str | None = None
        self._fences: dict[str, tuple[float, float]] = {}

    def _iter_raw(self, topic: str, start_log_ns: int | None = None) -> Iterator[tuple[int, Any]]:
        """(log_time ns, decoded message) of ``topic`` in log-time order from ``start_log_ns``;
        a message that cannot be decoded is skipped (warning ``skipped_frames``)."""
        raise NotImplementedError

    def _sensor_keys(self, sensor: str) -> tuple[dict[str, Any] | None, str, str]:
        """What the log says of ``sensor`` ("camera" or "sonar") beyond its messages: (keys
        as camera.yaml / sonar.yaml or None, prefix for messages about them, what to name
        where none are found)."""
        raise NotImplementedError

    def _choose_topics(self, camera_topic: str | None, sonar_topic: str | None) -> None:
        """Choose the camera and sonar topics (the given ones, checked, else found by type)
        and the navigation ones."""
        self.camera_topic = self._choose("camera", camera_topic)
        self.sonar_topic = self._choose("sonar", sonar_topic)
        self.depth_topic = self._nav_topic("depth")
        self.attitude_topic = self._nav_topic("attitude")
        self.dvl_topic = self._nav_topic("dvl")
        self.ins_topic = self._nav_topic("ins")
        self.mounts = McapMounts(self)

    def mount(self, kind: str) -> Mount:
        """The ``kind`` ("camera" / "sonar") sensor's mount (:mod:`uwfuse.io.mcap_mounts`)."""
        return self.mounts.mount(kind)

    def tf_static_messages(self) -> list[tuple[int, Any]]:
        """(log time ns, ``tf2_msgs/msg/TFMessage``) of the ``/tf_static`` topic, in log-time
        order; empty where there is none."""
        if self._topic_cid("/tf_static") is None:
            return []
        return list(self._iter_raw("/tf_static"))

    def sonar_beams_seen(self) -> dict[str, tuple[str, float]]:
        """``ProjectedSonarImage`` topic → (beam convention, fan tilt rad) of its first ping
        that decodes among the first :data:`INSPECT_PINGS` (``inspect``;
        :mod:`uwfuse.io.sonar_beams`); a topic none of whose pings decodes is left out."""
        out: dict[str, tuple[str, float]] = {}
        for topic in sorted(
            self._channels[c].topic for c in self._first_cids() if self._schema_name(c) == SONAR
        ):
            try:
                for n, (_t, msg) in enumerate(self._iter_raw(topic)):
                    if n >= INSPECT_PINGS:
                        break
                    try:
                        ping = decode_sonar(msg, topic, self.cfg.sonar_beam_convention)
                    except (InputError, *MALFORMED):
                        continue
                    out[topic] = (ping.convention, ping.tilt_rad)
                    break
            except InputError:
                continue
        return out

    # -------------------------------------------------------------- Source API
    def has_camera(self) -> bool:
        return self.camera_topic is not None

    def has_sonar(self) -> bool:
        return self.sonar_topic is not None

    def _fence(self, topic: str) -> tuple[float, float]:
        """(lo, hi) log times (ns) outside which a message of ``topic`` is an outlier."""
        fences = self._fences
        if topic not in fences:
            t = self._topic_times(topic)
            fences[topic] = outlier_fence(t if t is not None else np.zeros(0), self.cfg)
        return fences[topic]

    def _times(self, topic: str | None, what: str) -> np.ndarray:
        if topic is None:
            raise no_stream_error(what, self.path, self.streams())
        t = self._topic_times(topic)
        if t is None:
            t = np.asarray([lt for lt, _ in self._iter_raw(topic)], dtype=np.int64)
        lo, hi = self._fence(topic)
        return t[(t >= lo) & (t <= hi)]

    def camera_times(self) -> np.ndarray:
        """Log times (ns) of the camera messages (header stamps may differ slightly), plus
        ``[input] camera_time_offset_s``."""
        return self._times(self.camera_topic, "camera") + offset_ns(self.cfg.camera_time_offset_s)

    def sonar_times(self) -> np.ndarray:
        return self._times(self.sonar_topic, "sonar") + offset_ns(self.cfg.sonar_time_offset_s)

    def _iter_window(self, topic: str, kind: str, start_ns: int | None, end_ns: int | None):
        """(stamp, message) of ``topic`` with ``start_ns ≤ stamp < end_ns`` in stamp order:
        read from ``start_ns - stamp_slack_s`` in log time, outliers, repeated and late
        stamps dropped and counted (:mod:`uwfuse.io.stamps`)."""
        slack = int(self.cfg.stamp_slack_s * 1e9)
        lo, hi = self._fence(topic)
        start_log = None if start_ns is None else max(0, start_ns - slack)
        where = f"{self.path}: {topic}"

        def items():
            prev, same = None, 0
            for log_t, msg in self._iter_raw(topic, start_log):
                same = same + 1 if log_t == prev else 0
                prev = log_t
                key = f"{kind}:{log_t}" + (f"#{same}" if same else "")
                t = stamp_ns(msg, log_t)
                if not lo <= log_t <= hi or abs(t - log_t) > slack:
                    self.warnings.add(
                        "outlier_timestamp",
                        key,
                        f"{where}: {kind} frame stamped {t / 1e9:.9f} s at log time "
                        f"{log_t / 1e9:.9f} s is far outside the stream's times (log "
                        f"{lo / 1e9:.3f} … {hi / 1e9:.3f} s, stamp within "
                        f"{self.cfg.stamp_slack_s:g} s of log time); dropped",
                    )
                    continue
                yield log_t, t, key, msg
                if end_ns is not None and log_t >= end_ns + slack:
                    return

        for t, _key, msg in in_stamp_order(items(), self.warnings, where, kind):
            if (start_ns is None or t >= start_ns) and (end_ns is None or t < end_ns):
                yield t, msg

    @cached_property
    def first_camera_shape(self) -> tuple[int, int]:
        """(height, width) of the first readable camera frame."""
        first = next(self.iter_camera(), None)
        if first is None:
            raise InputError(f"{self.path}: camera topic {self.camera_topic}: no readable frame")
        h, w = first.image.shape[:2]
        return h, w

    @cached_property
    def _camera_info(self) -> CameraInfo:
        if self.camera_topic is None:
            raise no_stream_error("camera", self.path, self.streams())
        keys, _where, missing = self._sensor_keys("camera")
        meta = keys or {}
        h, w = self.first_camera_shape
        info_topic = self._camera_info_topic()
        d = dict(meta)
        m = next(self._iter_raw(info_topic), (None, None))[1] if info_topic else None
        if info_topic is not None and m is None:
            log.warning("%s: %s: no readable CameraInfo message", self.path, info_topic)
        if m is not None:
            d.update(camera_info_values(m, f"{self.path}: {info_topic}"))
        elif "fx" not in meta:
            require_intrinsics(
                self.cfg,
                f"{self.path}: camera {self.camera_topic}: no intrinsics (no "
                f"{CAMERA_INFO} topic and no {missing})",
            )
        where = f"{self.path}: camera: "
        return camera_info_from_mapping(d, w, h, self.cfg, self.mount("camera"), where)

    def camera_info(self) -> CameraInfo:
        return self._camera_info

    @cached_property
    def _sonar_geometry(self) -> SonarGeometry:
        before = {k: set(v) for k, v in self.warnings.items.items()}
        first = next(self.iter_sonar(), None)
        if first is None:
            skipped = [
                msg
                for kind in ("skipped_frames", "oversized_frames")
                for key, msg in self.warnings.items.get(kind, {}).items()
                if key not in before.get(kind, set())
            ]
            if skipped:
                raise InputError(
                    f"{self.path}: sonar topic {self.sonar_topic}: none of its "
                    f"{len(skipped)} messages is readable; the first: {skipped[0]}"
                )
            raise InputError(f"{self.path}: sonar topic {self.sonar_topic} has no messages")
        return first.geometry

    def sonar_geometry(self) -> SonarGeometry:
        return self._sonar_geometry

    def iter_camera(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[CameraFrame]:
        """Grayscale camera frames with ``start_ns ≤ stamp < end_ns``."""
        topic = self.camera_topic
        if topic is None:
            raise no_stream_error("camera", self.path, self.streams())
        compressed = self._schema_name(self._cid(topic)) == COMPRESSED
        i = 0
        cap = self.cfg.max_image_pixels
        decode = decode_compressed if compressed else decode_image
        off = offset_ns(self.cfg.camera_time_offset_s)
        for t, msg in self._iter_window(topic, "camera", *unshifted_window(start_ns, end_ns, off)):
            where = f"{self.path}: {topic} at {t} ns"
            img = self._decoded(t, where, decode, msg, where, cap)
            if img is None:
                continue
            yield CameraFrame(i, t + off, img)
            i += 1

    def _decoded(self, t: int, where: str, decode: Callable[..., Any], *args: Any) -> Any:
        """``decode(*args)``, or None with the frame at ``t`` (ns) counted in :attr:`warnings`
        as ``oversized_frames`` or ``skipped_frames`` (a malformed message)."""
        try:
            return decode(*args)
        except OversizedImage as e:
            self.warnings.add("oversized_frames", t, f"{e}; frame skipped")
        except MALFORMED as e:
            e = e if isinstance(e, BadFrame) else BadFrame(f"{where}: malformed message: {e}")
            self.warnings.add("skipped_frames", t, f"{e}; frame skipped")
        return None

    def iter_sonar(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[SonarFrame]:
        """Sonar pings with ``start_ns ≤ stamp < end_ns`` (polar, or a Cartesian fan image)."""
        topic = self.sonar_topic
        if topic is None:
            raise no_stream_error("sonar", self.path, self.streams())
        is_fan = self._schema_name(self._cid(topic)) == IMAGE
        keys, _where, _missing = self._sensor_keys("sonar")
        meta = keys or {}
        mount = self.mount("sonar")
        T, cfg, off = mount.T, self.cfg, offset_ns(self.cfg.sonar_time_offset_s)
        geom: SonarGeometry | None = None
        i = -1
        for t, msg in self._iter_window(topic, "sonar", *unshifted_window(start_ns, end_ns, off)):
            where = f"{self.path}: {topic} at {t} ns"
            i += 1
            if is_fan:
                img = self._decoded(t, where, decode_image, msg, where, self.cfg.max_image_pixels)
                if img is None:
                    continue
                if geom is None:
                    layout = self.cfg.sonar_image_layout
                    geom = sonar_geometry_from_mapping(
                        meta, img.shape[:2], self.cfg, mount, where + ": ", layout
                    )
                yield SonarFrame(i, t + off, img, geom)
                continue
            ping = self._decoded(t, where, decode_sonar, msg, where, cfg.sonar_beam_convention)
            if ping is None:
                continue
            self._note_ping(topic, ping)
            ranges = rescaled_ranges(ping.ranges_m, ping.sound_speed, cfg.sound_speed_mps)
            bearings = ping.bearings_rad
            if (
                geom is None
                or not np.array_equal(geom.ranges_m, ranges)
                or not np.array_equal(geom.bearings_rad, bearings)
                or geom.beam_convention != ping.convention
            ):
                if len(ranges) > 1 and np.any(np.diff(ranges) <= 0):
                    raise InputError(f"{where}: ranges must increase")
                tx = getattr(msg.ping_info, "tx_beamwidths", None)
                tx = [] if tx is None else list(tx)
                ap = (
                    float(tx[0])
                    if tx and tx[0] > 0
                    else math.radians(number(meta, "vertical_aperture_deg", where + ": ", 20.0))
                )
                says = True if mount.source == "config" else None  # a set mount keeps its tilt
                T_ping, why = tilted_mount(T, ping.tilt_rad, says, where + ": ")
                if why is not None:
                    self.warnings.add("sonar_tilt_mismatch", topic, why)
                geom = SonarGeometry(
                    ranges, bearings, T_ping, vertical_aperture_rad=ap,
                    beam_convention=ping.convention, mount_source=mount.source,
                )  # fmt: skip
            yield SonarFrame(i, t + off, ping.image, geom)

    def _note_ping(self, topic: str, ping: SonarPing) -> None:
        """Record the older beam convention (``sonar_beam_convention``) and a rescaled sound
        speed (``sound_speed_rescaled``), once per topic and value."""
        where = f"{self.path}: {topic}"
        if ping.convention == "z_forward":
            self.warnings.add(
                "sonar_beam_convention",
                f"{topic}:z_forward",
                f"{where}: beam directions in the older Z-forward convention (bearing = "
                "atan2(-y, z), +y to port, as sonar_image_proc reads them); read as such",
            )
        c, water = ping.sound_speed, self.cfg.sound_speed_mps
        if water > 0 and c > 0 and c != water:
            self.warnings.add(
                "sound_speed_rescaled",
                f"{topic}:{c:g}",
                f"{where}: pings computed ranges at {c:g} m/s; rescaled to the configured "
                f"{water:g} m/s (× {water / c:.4f})",
                level=logging.INFO,
            )

    def navigation(self) -> NavInputs:
        """The depth, attitude, DVL and INS samples of the file's navigation topics (None where
        it has none), frames converted (:mod:`uwfuse.io.nav_messages`)."""
        from uwfuse.io.nav_messages import (
            DVL,
            attitude_from_imu,
            depth_from_pressures,
            dvl_from_dvl_msgs,
            dvl_from_twists,
            ins_from_odometry,
        )

        c = self.cfg.nav
        d = a = None
        if self.depth_topic is not None:
            d = depth_from_pressures(
                self._iter_raw(self.depth_topic),
                c.water_density_kg_m3,
                c.surface_pressure_pa,
                c.gravity_mps2,
            )
        if self.attitude_topic is not None:
            a = attitude_from_imu(self._iter_raw(self.attitude_topic), c.imu_frames)
        v, dvl = None, self.dvl_topic
        if dvl is not None and self._schema_name(self._cid(dvl)) == DVL:
            v = dvl_from_dvl_msgs(self._iter_raw(dvl), self.mounts.velocity_axes)
        elif dvl is not None:
            v = dvl_from_twists(self._iter_raw(dvl), self.mounts.chained_axes)
        i = None if self.ins_topic is None else ins_from_odometry(self._iter_raw(self.ins_topic))
        return NavInputs(d, a, v, i)

    def ground_truth(self) -> GroundTruth | None:
        topic = self.ground_truth_topic()
        return None if topic is None else ground_truth_from_poses(self._iter_raw(topic))
