"""A small PNG reader (numpy and zlib only) for the picture tests: checks the signature and
the chunk CRCs, and decodes 8-bit grey, RGB and RGBA images without interlacing."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


def _unfilter(kind: int, line: bytes, up: bytearray, bpp: int) -> bytearray:
    """One scanline with its filter undone (plain integers: numpy scalars are slower)."""
    out = bytearray(line)
    n = len(out)
    if kind == 1:
        for i in range(bpp, n):
            out[i] = (out[i] + out[i - bpp]) & 255
    elif kind == 2:
        for i in range(n):
            out[i] = (out[i] + up[i]) & 255
    elif kind == 3:
        for i in range(n):
            left = out[i - bpp] if i >= bpp else 0
            out[i] = (out[i] + ((left + up[i]) >> 1)) & 255
    elif kind == 4:
        for i in range(n):
            a = out[i - bpp] if i >= bpp else 0
            b = up[i]
            c = up[i - bpp] if i >= bpp else 0
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            predictor = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            out[i] = (out[i] + predictor) & 255
    elif kind != 0:
        raise ValueError(f"unknown PNG filter {kind}")
    return out


def read_png(path: Path) -> np.ndarray:
    """The image as an array [height, width, channels] of uint8; ValueError if invalid."""
    data = Path(path).read_bytes()
    if not data.startswith(SIGNATURE):
        raise ValueError(f"{path} is not a PNG")
    pos, header, idat = len(SIGNATURE), None, b""
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        if zlib.crc32(kind + body) != crc:
            raise ValueError(f"{path}: bad CRC in chunk {kind!r}")
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
        pos += 12 + length
    if header is None:
        raise ValueError(f"{path}: no IHDR")
    width, height, depth, colour, _, _, interlace = header
    if depth != 8 or colour not in _CHANNELS or interlace:
        raise ValueError(f"{path}: only 8-bit, non-interlaced images are read here")
    channels = _CHANNELS[colour]
    raw = zlib.decompress(idat)
    stride = width * channels
    if len(raw) != height * (stride + 1):
        raise ValueError(f"{path}: image data of the wrong size")
    lines, previous = [], bytearray(stride)
    for y in range(height):
        row = raw[y * (stride + 1) : (y + 1) * (stride + 1)]
        previous = _unfilter(row[0], row[1:], previous, channels)
        lines.append(bytes(previous))
    return np.frombuffer(b"".join(lines), np.uint8).reshape(height, width, channels)


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the header."""
    data = Path(path).read_bytes()[:24]
    if not data.startswith(SIGNATURE):
        raise ValueError(f"{path} is not a PNG")
    return struct.unpack(">II", data[16:24])


def not_blank(image: np.ndarray) -> bool:
    """More than a flat frame: many distinct colours and visible contrast."""
    colours = np.unique(image.reshape(-1, image.shape[2]), axis=0)
    return len(colours) > 16 and float(image[..., :3].std()) > 5.0
