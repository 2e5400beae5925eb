"""Oculus ``.raw`` recordings the tests write themselves, so the Oculus tests stand alone.

The writer packs an ``OculusSimplePingResult`` (V1) field by field at the byte offsets of
Blueprint's ``Oculus.h`` (packed, little-endian), sharing no code with
:mod:`uwfuse.io.oculus`: a reader that misplaced a field disagrees with it. :func:`recording`
gives either three pings written here (the header values of liboculus's test recording, a
made-up near-static image) or liboculus's own recording from ``../shared/data`` where it is
present, with the image each ping holds.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from tests.helpers.data import shared_data_exists, shared_data_path
from tests.helpers.sonar_scene import synthetic_floor

# OculusMessageHeader (16 B) then OculusSimpleFireMessage (V1) then OculusSimplePingResult (V1)
OCULUS_ID = 0x4F53
MSG_SIMPLE_PING_RESULT = 0x23
HEADER_SIZE = 16
V1_SIZE = 122  # the bearings (int16, 1/100°) follow the struct
IMAGE_OFFSET = 2048  # where liboculus's recording puts the image (the bearings end at 634)
#: (name, struct format, offset from the message start)
V1_FIELDS = (
    ("oculus_id", "H", 0),
    ("src_device", "H", 2),
    ("dst_device", "H", 4),
    ("msg_id", "H", 6),
    ("msg_version", "H", 8),
    ("payload_size", "I", 10),
    ("spare2", "H", 14),
    ("master_mode", "B", 16),
    ("ping_rate", "B", 17),
    ("network_speed", "B", 18),
    ("gamma", "B", 19),
    ("flags", "B", 20),
    ("range_m", "d", 21),
    ("gain_percent", "d", 29),
    ("speed_of_sound_set", "d", 37),
    ("salinity", "d", 45),
    ("ping_id", "I", 53),
    ("status", "I", 57),
    ("frequency_hz", "d", 61),
    ("temperature_c", "d", 69),
    ("pressure", "d", 77),
    ("speed_of_sound_used", "d", 85),
    ("ping_start_time", "I", 93),
    ("data_size", "B", 97),
    ("range_resolution_m", "d", 98),
    ("n_ranges", "H", 106),
    ("n_beams", "H", 108),
    ("image_offset", "I", 110),
    ("image_size", "I", 114),
    ("message_size", "I", 118),
)

#: liboculus's test recording (three_pings_8bit.raw), as its header says
PING_ID0 = 415323
N_RANGES, N_BEAMS = 703, 256
RANGE_RESOLUTION_M = 0.0028421889710794315
SOUND_SPEED_MPS = 1490.658551265436
FREQUENCY_HZ = 2098880.5970149254
PING_BYTES = IMAGE_OFFSET + N_RANGES * N_BEAMS  # 182016


def bearing_table_cdeg(n_beams: int = N_BEAMS, half_fov_deg: float = 30.0) -> np.ndarray:
    """``n_beams`` bearings (int16, 1/100°) uniform in sin(bearing) over ±``half_fov_deg``,
    as an Oculus sends them (−3000, −2974, …, −11, 11, …, 3000 for 256 beams at ±30°)."""
    s = np.linspace(-1.0, 1.0, n_beams) * math.sin(math.radians(half_fov_deg))
    return np.round(np.degrees(np.arcsin(s)) * 100.0).astype(np.int16)


def v1_ping(
    image: np.ndarray,
    ping_id: int,
    *,
    bearings_cdeg: np.ndarray | None = None,
    range_resolution_m: float = RANGE_RESOLUTION_M,
    sound_speed_mps: float = SOUND_SPEED_MPS,
    frequency_hz: float = FREQUENCY_HZ,
) -> bytes:
    """One V1 ``SimplePingResult`` message of the 8-bit ``image`` (n_ranges × n_beams), no
    gains (fire flags 0x19: range in metres, simple return, 512 beams mode off)."""
    img = np.ascontiguousarray(image, np.uint8)
    n_ranges, n_beams = img.shape
    bearings = bearing_table_cdeg(n_beams) if bearings_cdeg is None else bearings_cdeg
    assert V1_SIZE + 2 * n_beams <= IMAGE_OFFSET
    size = IMAGE_OFFSET + img.size
    values = {
        "oculus_id": OCULUS_ID,
        "src_device": 7892,
        "msg_id": MSG_SIMPLE_PING_RESULT,
        "msg_version": 0,
        "payload_size": size - HEADER_SIZE,
        "master_mode": 2,
        "ping_rate": 195,
        "network_speed": 25,
        "gamma": 127,
        "flags": 0x19,
        "range_m": 2.0,
        "gain_percent": 50.0,
        "speed_of_sound_set": sound_speed_mps,
        "ping_id": ping_id,
        "frequency_hz": frequency_hz,
        "speed_of_sound_used": sound_speed_mps,
        "data_size": 0,  # dataSize8Bit
        "range_resolution_m": range_resolution_m,
        "n_ranges": n_ranges,
        "n_beams": n_beams,
        "image_offset": IMAGE_OFFSET,
        "image_size": img.size,
        "message_size": size,
    }
    out = bytearray(size)
    for name, fmt, off in V1_FIELDS:
        struct.pack_into("<" + fmt, out, off, values.get(name, 0))
    out[V1_SIZE : V1_SIZE + 2 * n_beams] = np.asarray(bearings, "<i2").tobytes()
    out[IMAGE_OFFSET:] = img.tobytes()
    return bytes(out)


def near_static_images(n: int = 3, seed: int = 0) -> np.ndarray:
    """``n`` pings (n × 703 × 256, uint8) of one made-up floor seen from one place: each the
    floor plus its own noise (σ 6.5 grey levels: consecutive pings differ by ≈ 7.5 on average,
    as liboculus's near-static recording does)."""
    floor = synthetic_floor(seed, (N_RANGES, N_BEAMS)).astype(np.float32)
    rng = np.random.default_rng(seed + 1)
    noisy = floor + rng.normal(0.0, 6.5, (n, *floor.shape)).astype(np.float32)
    return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class Recording:
    """Three consecutive V1 pings as one ``.raw`` file's bytes and the images they hold."""

    source: str  # "written" (here) or "liboculus" (../shared/data/oculus_pings)
    raw: bytes
    images: np.ndarray  # (3, 703, 256) uint8, rows = range bins, columns = beams

    def messages(self) -> list[bytes]:
        """The file's messages, one per ping."""
        return [self.raw[i : i + PING_BYTES] for i in range(0, len(self.raw), PING_BYTES)]


#: the recordings the Oculus tests run on: always the written one, liboculus's where present
SOURCES = ["written"] + (
    ["liboculus"]
    if shared_data_exists("oculus_pings", "three_pings_8bit.raw")
    and shared_data_exists("oculus_pings", "three_pings_polar_uint8.npy")
    else []
)


def recording(source: str) -> Recording:
    """The three-ping recording ``source`` names (one of :data:`SOURCES`)."""
    if source == "written":
        images = near_static_images(3)
        raw = b"".join(v1_ping(img, PING_ID0 + k) for k, img in enumerate(images))
        return Recording(source, raw, images)
    if source == "liboculus":
        raw = shared_data_path("oculus_pings", "three_pings_8bit.raw").read_bytes()
        images = np.load(shared_data_path("oculus_pings", "three_pings_polar_uint8.npy"))
        return Recording(source, raw, images)
    raise ValueError(f"unknown Oculus recording {source!r}")
