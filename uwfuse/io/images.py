"""Decoded pixels as the grey images the estimators track on, and image files as decoded.

Before decoding, the width × height an encoded image declares in its header (PNG, JPEG, TIFF,
``.npy``) is checked against a pixel cap, so a small file that would inflate to gigabytes is
refused (:class:`OversizedImage`) without allocating its pixels.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from uwfuse.errors import InputError


class OversizedImage(InputError):
    """An image declares more pixels than the ``[input] max_image_mpx`` cap: not decoded."""


def to_gray(img: np.ndarray, order: str = "bgr") -> np.ndarray:
    """Decoded pixels → one channel (uint8 or uint16 kept as is). ``order``: channel order of
    3/4-channel input ("bgr", "rgb", "bgra", "rgba")."""
    import cv2

    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    codes = {
        ("bgr", 3): cv2.COLOR_BGR2GRAY,
        ("rgb", 3): cv2.COLOR_RGB2GRAY,
        ("bgra", 4): cv2.COLOR_BGRA2GRAY,
        ("rgba", 4): cv2.COLOR_RGBA2GRAY,
        ("bgr", 4): cv2.COLOR_BGRA2GRAY,
        ("rgb", 4): cv2.COLOR_RGBA2GRAY,
    }
    code = codes.get((order, img.shape[2]))
    if code is None:
        raise InputError(f"cannot convert a {img.shape} image with channel order {order}")
    return cv2.cvtColor(np.ascontiguousarray(img), code)


def _jpeg_size(b: bytes) -> tuple[int, int] | None:
    """(width, height) from the first SOFn marker of a JPEG stream."""
    i = 2
    while i + 4 <= len(b):
        if b[i] != 0xFF:
            return None
        marker = b[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (seg,) = struct.unpack(">H", b[i + 2 : i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 9 > len(b):
                return None
            h, w = struct.unpack(">HH", b[i + 5 : i + 9])
            return w, h
        i += 2 + seg
    return None


def _tiff_size(b: bytes) -> tuple[int, int] | None:
    """(width, height) from the first IFD of a (classic) TIFF."""
    e = "<" if b[:2] == b"II" else ">"
    try:
        (ifd,) = struct.unpack(e + "I", b[4:8])
        (n,) = struct.unpack(e + "H", b[ifd : ifd + 2])
        dims: dict[int, int] = {}
        for k in range(min(n, 512)):
            o = ifd + 2 + 12 * k
            tag, typ, _cnt = struct.unpack(e + "HHI", b[o : o + 8])
            if tag in (256, 257):
                fmt = e + ("H" if typ == 3 else "I")
                dims[tag] = struct.unpack(fmt, b[o + 8 : o + 8 + struct.calcsize(fmt)])[0]
    except struct.error:
        return None
    return (dims[256], dims[257]) if len(dims) == 2 else None


def declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) an encoded PNG / JPEG / TIFF declares in its header; None if the
    header is not one of these (or too short to say)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return w, h
    if data[:2] == b"\xff\xd8":
        return _jpeg_size(data)
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return _tiff_size(data)
    return None


def check_pixels(w: int, h: int, max_pixels: int, where: str) -> None:
    """:class:`OversizedImage` if ``w × h`` exceeds ``max_pixels``."""
    if w * h > max_pixels:
        raise OversizedImage(
            f"{where}: image declares {w}×{h} px ({w * h / 1e6:.0f} Mpx), over the "
            f"max_image_mpx cap of {max_pixels / 1e6:g} Mpx; not decoded"
        )


def decode_bytes(data: bytes, where: str, max_pixels: int) -> np.ndarray | None:
    """An encoded image (PNG/JPEG/TIFF/…) as decoded, colour as BGR; None if cv2 cannot
    decode it; :class:`OversizedImage` (before decoding) if its header declares too many
    pixels. An empty buffer is None."""
    import cv2

    if not data:
        return None
    size = declared_size(data)
    if size is not None:
        check_pixels(size[0], size[1], max_pixels, where)
    try:
        return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        return None


def read_image_file(path: Path, max_pixels: int = 50_000_000) -> np.ndarray:
    """One image file (png/jpg/tiff/npy) as decoded (colour as BGR); its declared size is
    checked against ``max_pixels`` first (:class:`OversizedImage`)."""
    if path.suffix.lower() == ".npy":
        try:
            with path.open("rb") as fh:
                version = np.lib.format.read_magic(fh)
                fmt = np.lib.format
                read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
                shape, _, _ = read(fh)
            if len(shape) >= 2:
                check_pixels(int(shape[1]), int(shape[0]), max_pixels, str(path))
            a = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            raise InputError(f"{path}: unreadable .npy: {e}") from None
        if a.dtype.kind not in "uif" or a.ndim not in (2, 3):
            raise InputError(f"{path}: unsupported pixel array {a.dtype} {a.shape}")
        return a
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e.strerror or e}") from None
    img = decode_bytes(data, str(path), max_pixels)
    if img is None:
        raise InputError(f"{path}: cannot decode image")
    return img
