"""Image output: sRGB PNG (with exposure), PFM and .npy for linear HDR, standard-error images.

Images are linear RGB arrays of shape `(height, width, 3)` (or `(height, width)` grey) with
row 0 at the top. Writers are host-side (numpy); they accept JAX or numpy arrays.
"""

import os
import struct
import zlib
from pathlib import Path

import numpy as np


def _image(image, name: str = "image") -> np.ndarray:
    array = np.asarray(image)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] == 3)):
        raise ValueError(
            f"{name} must have shape (height, width, 3) or (height, width), got {array.shape}."
        )
    if array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"{name} is empty: shape {array.shape}.")
    if not np.issubdtype(array.dtype, np.floating):
        array = array.astype(np.float64)
    return array


def srgb_encode(linear) -> np.ndarray:
    """sRGB opto-electronic transfer function (IEC 61966-2-1) of linear values in [0, 1].

    `12.92 c` for `c <= 0.0031308`, else `1.055 c^(1/2.4) - 0.055`; same shape as the input.
    """
    c = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def tonemap(image, exposure: float = 0.0) -> np.ndarray:
    """8-bit sRGB of a linear image: scale by `2^exposure`, clamp to [0, 1], encode, round.

    Returns uint8 of the input's shape. Raises ValueError on NaN (an image with NaN is a bug
    upstream; +inf clamps to white).
    """
    array = _image(image)
    if np.isnan(array).any():
        raise ValueError(f"image contains {int(np.isnan(array).sum())} NaN values.")
    scaled = array.astype(np.float64) * 2.0**exposure
    return np.round(srgb_encode(scaled) * 255.0).astype(np.uint8)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def write_png(path: str | os.PathLike, linear_rgb, exposure: float = 0.0) -> Path:
    """Writes a linear image as an 8-bit sRGB PNG (see `tonemap`); returns the path.

    Args:
        path: output file name.
        linear_rgb: linear radiance, shape `(height, width, 3)` or `(height, width)` (grey).
        exposure: stops: the image is multiplied by `2^exposure` before clamping.
    """
    pixels = tonemap(linear_rgb, exposure)
    height, width = pixels.shape[:2]
    colour_type = 2 if pixels.ndim == 3 else 0
    rows = pixels.reshape(height, -1)
    # Filter type 0 (none) on every scanline.
    raw = b"".join(b"\x00" + row.tobytes() for row in rows)
    header = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    data = (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", header)
        + _chunk(b"IDAT", zlib.compress(raw, 6))
        + _chunk(b"IEND", b"")
    )
    path = Path(path)
    path.write_bytes(data)
    return path


def write_pfm(path: str | os.PathLike, image) -> Path:
    """Writes a linear float image as PFM (little-endian float32, lossless for float32 data).

    Args:
        path: output file name.
        image: shape `(height, width, 3)` (`PF`, colour) or `(height, width)` (`Pf`, grey);
            row 0 is the top (PFM stores rows bottom to top; this function flips them).
    """
    array = _image(image).astype(np.float32)
    height, width = array.shape[:2]
    magic = b"PF" if array.ndim == 3 else b"Pf"
    header = magic + b"\n" + f"{width} {height}\n".encode() + b"-1.0\n"
    path = Path(path)
    path.write_bytes(header + np.ascontiguousarray(array[::-1]).astype("<f4").tobytes())
    return path


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Reads a PFM file: float32 `(height, width, 3)` or `(height, width)`, row 0 at the top."""
    data = Path(path).read_bytes()
    parts, position = [], 0
    while len(parts) < 4:  # magic, width, height, scale: whitespace-separated tokens
        while data[position : position + 1].isspace():
            position += 1
        start = position
        while not data[position : position + 1].isspace():
            position += 1
        parts.append(data[start:position].decode("ascii"))
    position += 1  # the single whitespace character before the raster
    magic, width, height, scale = parts[0], int(parts[1]), int(parts[2]), float(parts[3])
    if magic not in ("PF", "Pf"):
        raise ValueError(f"{path} is not a PFM file (magic {magic!r}).")
    channels = 3 if magic == "PF" else 1
    order = "<f4" if scale < 0.0 else ">f4"
    count = width * height * channels
    raster = np.frombuffer(data, order, count=count, offset=position).astype(np.float32)
    shape = (height, width, 3) if channels == 3 else (height, width)
    return raster.reshape(shape)[::-1].copy()


def write_image(path: str | os.PathLike, image, exposure: float = 0.0) -> Path:
    """Writes `image` by the file suffix: `.png` (sRGB, `exposure`), `.pfm`, or `.npy` (as is)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        return write_png(path, image, exposure)
    if suffix == ".pfm":
        return write_pfm(path, image)
    if suffix == ".npy":
        np.save(path, _image(image))
        return path
    raise ValueError(f"unknown image suffix {suffix!r}: use .png, .pfm or .npy.")


def write_estimate_images(
    prefix: str | os.PathLike, estimate, exposure: float = 0.0
) -> dict[str, Path]:
    """Saves a per-pixel `Estimate` (fields of shape `(height, width, 3)`) as images.

    Writes `<prefix>.pfm` (mean, linear), `<prefix>.png` (mean, sRGB with `exposure`) and
    `<prefix>_standard_error.pfm` (the per-pixel standard error of the mean, linear).

    Returns:
        `{"mean_pfm": ..., "mean_png": ..., "standard_error_pfm": ...}` paths.
    """
    prefix = Path(prefix)
    mean = np.asarray(estimate.mean)
    error = np.asarray(estimate.standard_error)
    return {
        "mean_pfm": write_pfm(prefix.with_name(prefix.name + ".pfm"), mean),
        "mean_png": write_png(prefix.with_name(prefix.name + ".png"), mean, exposure),
        "standard_error_pfm": write_pfm(
            prefix.with_name(prefix.name + "_standard_error.pfm"), error
        ),
    }
