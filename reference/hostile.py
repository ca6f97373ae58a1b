"""Hostile files for testing the input checks: what a careless or malicious user can hand in.

Small on disk, huge once decoded: the readers must refuse them from their headers
(:func:`reference.io.image_size` and the readers' ``max_pixels``), never by decoding them. Used by the hostile-input
tests and ``benchmarks/hostile.py``.

>>> bomb = png_bomb(20000, 20000)
>>> len(bomb) < 100_000, bomb[:8] == b"\\x89PNG\\r\\n\\x1a\\n"
(True, True)
"""

from __future__ import annotations

import struct
import zlib


def png_bomb(width: int, height: int) -> bytes:
    """A valid 1-bit grey PNG of ``width × height`` zeros: kilobytes on disk, gigabytes decoded."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    row = b"\x00" * (1 + (width + 7) // 8)
    z = zlib.compressobj(9)
    idat = b"".join(z.compress(row) for _ in range(height)) + z.flush()
    ihdr = struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def jpeg_claiming(jpeg: bytes, width: int, height: int) -> bytes:
    """A real JPEG whose start-of-frame header is rewritten to declare ``width × height``."""
    b = bytearray(jpeg)
    i = 2
    while i < len(b):
        m = b[i + 1]
        if 0xC0 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC):
            b[i + 5:i + 7] = struct.pack(">H", height)
            b[i + 7:i + 9] = struct.pack(">H", width)
            return bytes(b)
        i += 2 + struct.unpack(">H", b[i + 2:i + 4])[0]
    raise ValueError("no start-of-frame marker in the JPEG")
