"""Blueprint Oculus multibeam pings as liboculus records them (``.raw`` files).

A ``.raw`` file is what liboculus's ``oculus_client -o`` writes and its ``RawSonarPlayer``
reads: the sonar's network messages back to back, each an ``OculusMessageHeader`` (16 bytes:
``oculusId`` 0x4f53, source and destination device, ``msgId``, ``msgVersion``,
``payloadSize``, spare) followed by ``payloadSize`` bytes; no framing or time of its own.
``msgId`` 0x23 is a ``SimplePingResult``: ``msgVersion`` 0 or 1 → ``OculusSimplePingResult``
(V1, 122 bytes), 2 → ``OculusSimplePingResult2`` (V2, 202 bytes), both packed little-endian
(Blueprint's ``Oculus.h``). After the struct: ``nBeams`` int16 bearings in 1/100 degree; at
``imageOffset`` from the message start, ``imageSize`` bytes of ``nRanges`` rows of ``nBeams``
samples of ``dataSize`` (8/16/32-bit, little-endian), each row prefixed by its 4-byte float
gain when the fire flags' bit 2 (send gain) is set. Other message types are skipped.

As liboculus and its ROS driver read a ping: range bin ``i`` is at ``(i + 0.5)·rangeResolution``
m; the image is the samples as sent (the gains are kept beside it, not applied: the driver
publishes them separately as the TVG); a positive bearing is to starboard (the driver's beam
direction ``(0, −sin b, cos b)`` in the Z-forward convention with +y to port), our convention.

Ping times: V2 carries ``pingStartTime`` in seconds from sonar power-up; V1's ``uint32``
``pingStartTime`` has no documented unit, so V1 pings are timed by the folder
(``sonar/times.csv`` with columns ``ping, t``, or ``ping_rate_hz`` and ``start_time`` in
sonar.yaml). Times inside uwfuse are integer ns.

With ``[input] sound_speed_mps`` set, each ping's ranges, computed by the sonar at its
``speedOfSoundUsed``, are rescaled to it (:func:`uwfuse.io.sonar_beams.rescaled_ranges`;
warning ``sound_speed_rescaled``, at INFO).
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.config import InputConfig
from uwfuse.io.frames import SonarFrame, SonarGeometry
from uwfuse.io.mounts import Mount
from uwfuse.io.sonar_beams import rescaled_ranges
from uwfuse.io.warnings import Warnings

log = logging.getLogger("uwfuse")

OCULUS_ID = 0x4F53
MSG_SIMPLE_PING_RESULT = 0x23
#: fire-message flag bit 2 (liboculus ``FlagBits::DoSendGain``): rows carry their gain
FLAG_SEND_GAIN = 0x04

_HEADER = struct.Struct("<HHHHHIH")  # OculusMessageHeader
_FIRE = "BBBBBdddd"  # masterMode, pingRate, networkSpeed, gamma, flags, range, gain, sos, sal
#: V1: OculusSimpleFireMessage + OculusSimplePingResult
_PING_V1 = struct.Struct("<" + "HHHHHIH" + _FIRE + "IIddddIBdHHIII")
#: V2: OculusSimpleFireMessage2 (+ extFlags, reserved[8]) + OculusSimplePingResult2
_PING_V2 = struct.Struct("<" + "HHHHHIH" + _FIRE + "I8I" + "IIddddddddBdHH4IIII")
_DTYPES = {0: "<u1", 1: "<u2", 3: "<u4"}  # DataSizeType → numpy; 24-bit is not read


@dataclass(frozen=True)
class OculusPing:
    """One ``SimplePingResult`` as found in a ``.raw`` file (image not yet read).

    ``offset``: byte offset of the message in ``path``; ``ping_start_time``: the ping's own
    clock as sent (V2: s from power-up; V1: counts of an undocumented unit);
    ``range_resolution_m``: m per range bin; ``bearings_cdeg``: int16 bearings, 1/100 degree;
    ``data_size``: bytes per sample; ``has_gain``: rows carry a float gain prefix.
    """

    path: Path
    offset: int
    version: int
    ping_id: int
    ping_start_time: float
    flags: int
    frequency_hz: float
    speed_of_sound_mps: float
    gain_percent: float
    range_resolution_m: float
    n_ranges: int
    n_beams: int
    data_size: int
    image_offset: int
    image_size: int
    bearings_cdeg: tuple[int, ...]

    @property
    def has_gain(self) -> bool:
        return bool(self.flags & FLAG_SEND_GAIN)

    @property
    def packet_size(self) -> int:
        """Bytes from the message start that :meth:`decode` needs (to the image's end)."""
        return self.image_offset + self.image_size

    @property
    def time_ns(self) -> int | None:
        """The ping's own clock in integer ns (V2 only; None for V1)."""
        return round(self.ping_start_time * 1e9) if self.version == 2 else None

    def decode(self, packet: bytes) -> tuple[np.ndarray, np.ndarray | None]:
        """(image (n_ranges, n_beams) of uint8/uint16/uint32 as sent, gains (n_ranges,)
        float32 or None) from the message's bytes."""
        dt = np.dtype(f"<u{self.data_size}")
        stride = self.n_beams * self.data_size + (4 if self.has_gain else 0)
        rows = np.frombuffer(packet, np.uint8, self.n_ranges * stride, self.image_offset).reshape(
            self.n_ranges, stride
        )
        gains = None
        if self.has_gain:
            gains = rows[:, :4].copy().view("<f4").ravel().astype(np.float32)
            rows = rows[:, 4:]
        image = np.ascontiguousarray(rows).view(dt).reshape(self.n_ranges, self.n_beams)
        return image.astype(dt.newbyteorder("="), copy=False), gains


def _read_ping(fh: BinaryIO, path: Path, off: int, version: int, size: int) -> OculusPing:
    """Parse and check the ``SimplePingResult`` of a ``size``-byte message at byte ``off``."""
    st = _PING_V2 if version == 2 else _PING_V1
    where = f"{path}: byte {off}: SimplePingResult V{version}"
    fh.seek(off)
    buf = fh.read(min(size, st.size))
    if len(buf) < st.size:
        raise InputError(f"{where}: message of {size} B is shorter than its {st.size}-B struct")
    v = st.unpack(buf)
    fire = v[7:16]
    flags = fire[4]
    if version == 1:
        ping_id, _status, freq, _temp, _press, sos, t0, dsz, res, nr, nb, io, isz, _ms = v[16:]
    else:
        ping_id, _status, freq, _temp, _press, _hd, _pt, _rl, sos, t0, dsz, res, nr, nb = v[25:39]
        io, isz, _ms = v[-3:]
    if dsz not in _DTYPES:
        raise InputError(f"{where}: unsupported data size code {dsz} (8/16/32-bit are read)")
    nbytes = np.dtype(_DTYPES[dsz]).itemsize
    gain = bool(flags & FLAG_SEND_GAIN)
    expect = nbytes * nr * nb + (4 * nr if gain else 0)
    if nr < 2 or nb < 2 or isz != expect:
        raise InputError(
            f"{where}: image size {isz} B does not match {nr} ranges × {nb} beams × "
            f"{nbytes} B{' + gains' if gain else ''} = {expect} B"
        )
    if io < st.size + 2 * nb or io + isz > size:
        raise InputError(
            f"{where}: image at bytes {io}..{io + isz} lies outside the {size}-B message "
            f"after its {nb} bearings"
        )
    if not (res > 0 and math.isfinite(res)):
        raise InputError(f"{where}: range resolution {res} m is not positive")
    bearings = struct.unpack(f"<{nb}h", fh.read(2 * nb))
    return OculusPing(
        path, off, version, ping_id, float(t0), flags, freq, sos, fire[6], res, nr, nb,
        nbytes, io, isz, bearings,
    )  # fmt: skip


def scan_raw(path: Path) -> list[OculusPing]:
    """Every ``SimplePingResult`` in a liboculus ``.raw`` file, in file order.

    A file that does not start with an Oculus message, a message that runs past the end of
    the file, or a ping whose sizes disagree is an :class:`InputError` naming the byte."""
    pings: list[OculusPing] = []
    size = path.stat().st_size
    with path.open("rb") as fh:
        off = 0
        while off < size:
            fh.seek(off)
            head = fh.read(_HEADER.size)
            if len(head) < _HEADER.size:
                raise InputError(
                    f"{path}: truncated at byte {off}: {len(head)} B of a 16-B message header"
                )
            oid, _src, _dst, msg_id, ver, payload, _spare = _HEADER.unpack(head)
            if oid != OCULUS_ID:
                what = "not an Oculus .raw file" if off == 0 else "not an Oculus message"
                raise InputError(
                    f"{path}: byte {off}: {what} (id 0x{oid:04x}, expected 0x{OCULUS_ID:04x})"
                )
            n = _HEADER.size + payload
            if off + n > size:
                raise InputError(
                    f"{path}: truncated at byte {off}: message of {n} B, {size - off} B left"
                )
            if msg_id == MSG_SIMPLE_PING_RESULT:
                if ver not in (0, 1, 2):
                    raise InputError(f"{path}: byte {off}: SimplePingResult version {ver} unknown")
                pings.append(_read_ping(fh, path, off, 2 if ver == 2 else 1, n))
            off += n
    return pings


def _geometry_key(p: OculusPing, by_speed: bool = False) -> tuple:
    """What makes two pings' polar geometry the same (their sound speed too when ranges are
    rescaled by it)."""
    speed = p.speed_of_sound_mps if by_speed else None
    return (p.n_ranges, p.range_resolution_m, p.bearings_cdeg, speed)


class OculusStream:
    """The pings of a mission folder's ``sonar/*.raw`` files, in file-name then file order,
    with their times and geometry (the mount and vertical aperture from sonar.yaml)."""

    def __init__(
        self,
        files: list[Path],
        yaml: dict[str, Any] | None,
        cfg: InputConfig,
        read_times: Callable[[Path, str], tuple[list[str], np.ndarray]],
        yaml_path: Path,
        mount: Callable[[], Mount],
        warnings: Warnings | None = None,
    ):
        """``mount``: resolves the sonar's mount (:mod:`uwfuse.io.mounts`) when a geometry is
        first needed; ``warnings``: where ``sound_speed_rescaled`` is noted."""
        self.files = files
        water = float(cfg.sound_speed_mps)
        self._by_speed = water > 0
        self._mount = mount
        self._yaml = yaml or {}
        self._where = f"{yaml_path}: "
        pings = [p for f in files for p in scan_raw(f)]
        if not pings:
            names = ", ".join(f.name for f in files[:3]) + (", ..." if len(files) > 3 else "")
            raise InputError(f"{files[0].parent}: no SimplePingResult message in {names}")
        self._aperture = math.radians(float(self._yaml.get("vertical_aperture_deg", 20.0)))
        #: (ranges m, bearings rad) of each ping geometry
        self._polar: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        for p in pings:
            k = self._key(p)
            if k not in self._polar:
                b = np.radians(np.asarray(p.bearings_cdeg, float) / 100.0)
                if np.any(np.diff(b) <= 0):
                    raise InputError(f"{p.path}: byte {p.offset}: bearings do not increase")
                r = (np.arange(p.n_ranges) + 0.5) * p.range_resolution_m
                c = p.speed_of_sound_mps
                if self._by_speed:
                    r = rescaled_ranges(r, c, water)
                if warnings is not None and self._by_speed and c > 0 and c != water:
                    warnings.add(
                        "sound_speed_rescaled",
                        f"sonar/:{c:g}",
                        f"{p.path}: pings computed ranges at {c:g} m/s; rescaled to the "
                        f"configured {water:g} m/s (× {water / c:.4f})",
                        level=logging.INFO,
                    )
                self._polar[k] = (r, b)
        idx, t, self.time_source = self._times(pings, yaml_path.parent / "sonar", read_times)
        self.pings = [pings[i] for i in idx]
        #: None for untimed (V1) pings: :attr:`time_source` then says what is missing
        self._t_ns = t

    def _key(self, p: OculusPing) -> tuple:
        return _geometry_key(p, self._by_speed)

    @cached_property
    def _geoms(self) -> dict[tuple, SonarGeometry]:
        m = self._mount()
        return {
            k: SonarGeometry(r, b, m.T, vertical_aperture_rad=self._aperture, mount_source=m.source)
            for k, (r, b) in self._polar.items()
        }

    @property
    def geometry(self) -> SonarGeometry:
        """The first ping's geometry."""
        return self._geoms[self._key(self.pings[0])]

    def _times(
        self, pings: list[OculusPing], d: Path, read_times: Callable
    ) -> tuple[list[int], np.ndarray | None, str]:
        """(ping indices kept, their times ns, where the times came from); times None and
        the text what to give for V1 pings with neither times.csv nor ping_rate_hz."""
        y = self._yaml
        times = d / "times.csv"
        if times.exists():
            keys, t = read_times(times, "ping")
            try:
                idx = [int(k) for k in keys]
            except ValueError:
                raise InputError(
                    f"{times}: column ping must hold ping numbers (0, 1, ...)"
                ) from None
            bad = [i for i in idx if not 0 <= i < len(pings)]
            if bad:
                raise InputError(f"{times}: ping {bad[0]} not in the {len(pings)} pings of {d}")
            if len(idx) < len(pings):
                log.warning("%s: %d of %d pings have a time", times, len(idx), len(pings))
            return idx, t, "sonar/times.csv"
        t0 = float(y.get("start_time", 0.0))
        if "ping_rate_hz" in y:
            rate = float(y["ping_rate_hz"])
            if not rate > 0:
                raise InputError(f"{self._where}ping_rate_hz must be > 0, got {rate}")
            t = np.round((t0 + np.arange(len(pings)) / rate) * 1e9).astype(np.int64)
            return list(range(len(pings))), t, "sonar.yaml ping_rate_hz"
        v1 = next((p for p in pings if p.version == 1), None)
        if v1 is not None:
            why = (
                f"{v1.path}: V1 SimplePingResult pings carry no time of a documented unit; give "
                f"sonar/times.csv (ping, t) or ping_rate_hz (and start_time) in sonar.yaml"
            )
            return list(range(len(pings))), None, why
        t = np.array([p.time_ns for p in pings], dtype=np.int64) + round(t0 * 1e9)
        back = np.nonzero(np.diff(t) <= 0)[0]
        if len(back):
            p = pings[back[0] + 1]
            raise InputError(
                f"{p.path}: byte {p.offset}: pingStartTime {p.ping_start_time:.6f} s does not "
                f"follow the previous ping's; give sonar/times.csv (ping, t)"
            )
        return list(range(len(pings))), t, "pingStartTime (V2)"

    @property
    def timed(self) -> bool:
        """The pings have times (else :attr:`t_ns` is an :class:`InputError` saying why)."""
        return self._t_ns is not None

    @property
    def t_ns(self) -> np.ndarray:
        """(n,) int64 ns of the pings."""
        if self._t_ns is None:
            raise InputError(self.time_source)
        return self._t_ns

    @property
    def ping_files(self) -> list[Path]:
        """The file of each ping."""
        return [p.path for p in self.pings]

    def describe(self) -> str:
        """``Oculus SimplePingResult V1, 8-bit`` (the stream type for ``inspect``)."""
        vs = "/".join(f"V{v}" for v in sorted({p.version for p in self.pings}))
        bits = "/".join(f"{8 * s}-bit" for s in sorted({p.data_size for p in self.pings}))
        return f"Oculus SimplePingResult {vs}, {bits}"

    def details(self) -> list[str]:
        """One line per geometry: beams, bearings, ranges, bit depth, gain, times."""
        out = []
        for k, (_r, b_rad) in self._polar.items():
            ps = [p for p in self.pings if self._key(p) == k]
            if not ps:
                continue
            p = ps[0]
            b = np.degrees(b_rad)
            out.append(
                f"{len(ps)} pings: {p.n_beams} beams {b[0]:+.2f}…{b[-1]:+.2f}°, {p.n_ranges} "
                f"ranges × {p.range_resolution_m * 1000:.3f} mm (to "
                f"{p.n_ranges * p.range_resolution_m:.3f} m), {8 * p.data_size}-bit, "
                f"{'gains per range (not applied)' if p.has_gain else 'no gains'}, "
                f"{p.frequency_hz / 1e6:.2f} MHz, sound speed {p.speed_of_sound_mps:.2f} m/s; "
                + (f"times from {self.time_source}" if self.timed else "no times")
            )
        if not self.timed:
            out.append(self.time_source.split(": ", 1)[-1])
        return out

    def iter_frames(self, a: int, b: int) -> Iterator[SonarFrame]:
        """Pings ``a ≤ i < b`` as polar :class:`SonarFrame` (rows = range bins)."""
        fh: BinaryIO | None = None
        cur = None
        try:
            for i in range(a, b):
                p = self.pings[i]
                if p.path != cur:
                    if fh is not None:
                        fh.close()
                    fh, cur = p.path.open("rb"), p.path
                assert fh is not None
                fh.seek(p.offset)
                img, _gains = p.decode(fh.read(p.packet_size))
                yield SonarFrame(i, int(self.t_ns[i]), img, self._geoms[self._key(p)])
        finally:
            if fh is not None:
                fh.close()
