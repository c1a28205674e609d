"""16-bit depth PNG files: read with validation, write atomically.

A depth PNG is single-channel, 16-bit, one stored unit per pixel (millimetres in the native format),
0 meaning "no reading". The header is checked by hand before decoding so that a wrong file is
reported as what it is (8-bit, colour, truncated, wrong size) rather than as an OpenCV failure.
"""

from __future__ import annotations

import os
import struct
import tempfile
import zlib
from pathlib import Path

import cv2
import numpy as np

from .._validate import check_float_depth
from ..errors import DepthImageError

__all__ = ["read_depth_png", "write_depth_png", "depth_units_from_metres", "metres_from_depth_units"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOUR_TYPES = {0: "greyscale", 2: "RGB", 3: "palette", 4: "greyscale+alpha", 6: "RGBA"}


def _check_png_header(data: bytes, path: Path) -> tuple[int, int]:
    """Return ``(width, height)`` after checking signature, IHDR, 16-bit greyscale and IEND."""
    if len(data) < 8 or data[:8] != _SIGNATURE:
        raise DepthImageError(f"{path}: expected a PNG file (signature 89 50 4E 47), got {data[:8]!r}")
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise DepthImageError(f"{path}: expected an IHDR chunk after the PNG signature, file is truncated or corrupt")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", data[16:26])
    crc = struct.unpack(">I", data[29:33])[0]
    if zlib.crc32(data[12:29]) & 0xFFFFFFFF != crc:
        raise DepthImageError(f"{path}: the PNG header (IHDR) checksum does not match, the file is corrupt")
    if bit_depth != 16 or colour_type != 0:
        kind = _COLOUR_TYPES.get(colour_type, f"colour type {colour_type}")
        raise DepthImageError(f"{path}: expected a 16-bit single-channel (greyscale) depth PNG, got {bit_depth}-bit {kind}")
    if len(data) < 45 or data[-12:-8] != b"\x00\x00\x00\x00" or data[-8:-4] != b"IEND":
        raise DepthImageError(f"{path}: expected the PNG to end with an IEND chunk, the file is truncated")
    return width, height


def read_depth_png(path, expected_shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read a 16-bit depth PNG.

    Returns ``(H, W) uint16``. Raises :class:`DepthImageError` naming the file when it is missing,
    not a PNG, truncated, not 16-bit greyscale, or not of ``expected_shape`` ``(H, W)``.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except (OSError, ValueError) as exc:  # ValueError: a path with a NUL or an unencodable character
        raise DepthImageError(f"{path}: cannot read the depth image ({getattr(exc, 'strerror', None) or exc})") from exc
    width, height = _check_png_header(data, path)
    if expected_shape is not None and (height, width) != tuple(expected_shape):
        raise DepthImageError(
            f"{path}: expected a depth image of {expected_shape[1]}x{expected_shape[0]} (width x height) "
            f"as the camera says, got {width}x{height}"
        )
    try:
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:  # e.g. a header claiming more pixels than OpenCV accepts
        image = None
    if image is None or image.dtype != np.uint16 or image.shape != (height, width):
        raise DepthImageError(f"{path}: the PNG data cannot be decoded as a {width}x{height} 16-bit image (corrupt data)")
    return image


def write_depth_png(path, depth_units: np.ndarray, overwrite: bool = False) -> None:
    """Write ``depth_units : (H, W) uint16`` as a PNG, atomically (temporary file then rename)."""
    path = Path(path)
    array = np.asarray(depth_units)
    if array.dtype != np.uint16 or array.ndim != 2:
        raise ValueError(f"Expected a (H, W) uint16 depth image, got {array.dtype} with shape {array.shape}")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: refusing to write over an existing file")
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(array))
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode the depth image")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".png")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(encoded.tobytes())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def depth_units_from_metres(depth_m: np.ndarray, depth_scale: float, what: str = "depth") -> np.ndarray:
    """Float depth in metres (0 = no reading) to stored uint16 units; rejects NaN, negative, too far."""
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"Expected {what} as a (H, W) array, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"Expected {what} as floating-point metres, got dtype {depth.dtype}")
    check_float_depth(depth, what)
    with np.errstate(over="ignore"):  # in float64 (float16 would round to 16 units near 40 m); overflow gives inf, rejected below
        units = np.rint(depth.astype(np.float64) / depth_scale)
    if units.max(initial=0) > 65535:
        raise ValueError(
            f"Expected {what} below {65535 * depth_scale:.3f} m to fit 16-bit units of {depth_scale} m, "
            f"got a maximum of {float(depth.max()):.3f} m"
        )
    return units.astype(np.uint16)


def metres_from_depth_units(depth_units: np.ndarray, depth_scale: float) -> np.ndarray:
    """Stored units to float32 metres (0 stays 0 = no reading)."""
    return depth_units.astype(np.float32) * np.float32(depth_scale)
