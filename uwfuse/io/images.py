"""Decoded pixels as the grey images the estimators track on, and image files as decoded."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uwfuse.errors import InputError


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


def read_image_file(path: Path) -> np.ndarray:
    """One image file (png/jpg/tiff/npy) as decoded (colour as BGR)."""
    import cv2

    if path.suffix.lower() == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            raise InputError(f"{path}: unreadable .npy: {e}") from None
        if a.dtype.kind not in "uif" or a.ndim not in (2, 3):
            raise InputError(f"{path}: unsupported pixel array {a.dtype} {a.shape}")
        return a
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: cannot decode image")
    return img
