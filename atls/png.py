"""Reading a PNG back without an imaging library: what a test needs to check a screenshot."""

from __future__ import annotations

import struct
import zlib

__all__ = ["png_size", "png_pixels"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(png: bytes) -> tuple[int, int]:
    """``(width, height)`` from a PNG's header."""
    if png[:8] != _SIGNATURE:
        raise ValueError("not a PNG")
    return struct.unpack(">II", png[16:24])


def _chunks(png: bytes) -> tuple[tuple[int, ...], bytes]:
    """The IHDR fields and the concatenated IDAT data."""
    pos, idat, header = 8, bytearray(), ()
    while pos < len(png):
        (length,) = struct.unpack(">I", png[pos:pos + 4])
        kind = png[pos + 4:pos + 8]
        data = png[pos + 8:pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", data)
        elif kind == b"IDAT":
            idat += data
        elif kind == b"IEND":
            break
    return header, bytes(idat)


def _paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else (b if pb <= pc else c)


def _unfilter(f: int, line: bytearray, prev: bytearray, bpp: int) -> None:
    """Undo one row's filter (PNG spec, section 9) in place."""
    n = len(line)
    if f == 1:
        for i in range(bpp, n):
            line[i] = (line[i] + line[i - bpp]) & 0xFF
    elif f == 2:
        for i in range(n):
            line[i] = (line[i] + prev[i]) & 0xFF
    elif f == 3:
        for i in range(n):
            left = line[i - bpp] if i >= bpp else 0
            line[i] = (line[i] + ((left + prev[i]) >> 1)) & 0xFF
    elif f == 4:
        for i in range(n):
            a = line[i - bpp] if i >= bpp else 0
            c = prev[i - bpp] if i >= bpp else 0
            line[i] = (line[i] + _paeth(a, prev[i], c)) & 0xFF


def png_pixels(png: bytes) -> tuple[int, int, list[bytes]]:
    """``(width, height, rows)`` of an 8-bit RGB or RGBA, non-interlaced PNG (what Chromium
    writes), each row as RGB bytes (alpha dropped)."""
    if png[:8] != _SIGNATURE:
        raise ValueError("not a PNG")
    header, idat = _chunks(png)
    if not header:
        raise ValueError("a PNG without a header")
    width, height, depth, ctype, _, _, interlace = header
    if depth != 8 or ctype not in (2, 6) or interlace:
        raise ValueError(f"unsupported PNG (bit depth {depth}, colour type {ctype}, interlace {interlace})")
    bpp = 3 if ctype == 2 else 4
    raw = zlib.decompress(idat)
    stride = width * bpp
    rows: list[bytes] = []
    prev = bytearray(stride)
    for y in range(height):
        start = y * (stride + 1)
        line = bytearray(raw[start + 1:start + 1 + stride])
        _unfilter(raw[start], line, prev, bpp)
        prev = line
        rgb = bytearray(line)  # a copy: the next row is unfiltered against this one, alpha included
        if bpp == 4:
            del rgb[3::4]
        rows.append(bytes(rgb))
    return width, height, rows
