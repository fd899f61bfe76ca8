"""Small, pure JPEG helpers for the camera drivers (no decoding).

Webcams that stream MJPEG hand over one JPEG per frame, and the recorder stores those bytes
as they came. Two facts about such bytes matter downstream:

* the picture size is in the SOFn segment, so it can be read without decoding;
* many UVC webcams leave out the Huffman tables (DHT) and rely on the standard tables of
  ITU-T T.81 Annex K (the "AVI1"/MJPEG convention). Such frames decode in FFmpeg and
  libjpeg-turbo's MJPEG path but not in every JPEG viewer (Foxglove's Image panel uses the
  browser's decoder), so :func:`ensure_huffman_tables` inserts the standard tables, exactly as
  FFmpeg's ``mjpeg2jpeg`` bitstream filter does. That is a byte splice, not a re-encode.
"""

from __future__ import annotations

import functools
import struct

SOI = b"\xff\xd8"
_SOF_MARKERS = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_STANDALONE = {0x01, *range(0xD0, 0xD8)}  # TEM, RSTn: no length field


def is_jpeg(data: bytes) -> bool:
    return len(data) > 4 and data[:2] == SOI


def iter_segments(data: bytes):
    """``(marker, start, end)`` for each header segment up to and including SOS.

    ``start`` is the offset of the 0xFF of the marker, ``end`` the offset just past the
    segment. Raises ValueError on bytes that are not a JPEG header.
    """
    if not is_jpeg(data):
        raise ValueError("not a JPEG (no SOI marker at the start)")
    i = 2
    n = len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise ValueError(f"corrupt JPEG header: expected a marker at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _STANDALONE:
            yield marker, i, i + 2
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        end = i + 2 + length
        if end > n:
            raise ValueError("truncated JPEG header")
        yield marker, i, end
        if marker == 0xDA:  # SOS: entropy-coded data follows
            return
        i = end


def jpeg_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` from the SOFn segment; ValueError if there is none."""
    for marker, start, _end in iter_segments(data):
        if marker in _SOF_MARKERS:
            height, width = struct.unpack(">HH", data[start + 5 : start + 9])
            return width, height
    raise ValueError("JPEG has no SOF segment (no picture size)")


def has_huffman_tables(data: bytes) -> bool:
    return any(marker == 0xC4 for marker, _s, _e in iter_segments(data))


@functools.lru_cache(maxsize=1)
def standard_dht_segments() -> bytes:
    """The four Annex K Huffman tables as DHT segment bytes.

    libjpeg writes exactly these tables when it is not asked to optimise them, so they are
    taken from a tiny JPEG that OpenCV encodes, rather than typed in by hand.
    """
    import cv2
    import numpy as np

    ok, buf = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8), [cv2.IMWRITE_JPEG_OPTIMIZE, 0])
    if not ok:  # pragma: no cover - OpenCV always has a JPEG encoder
        raise RuntimeError("OpenCV could not encode a JPEG")
    data = buf.tobytes()
    return b"".join(data[s:e] for m, s, e in iter_segments(data) if m == 0xC4)


def ensure_huffman_tables(data: bytes) -> bytes:
    """Return ``data`` with the standard DHT segments inserted before SOS if it has none."""
    insert_at = None
    for marker, start, _end in iter_segments(data):
        if marker == 0xC4:
            return data
        if marker == 0xDA:
            insert_at = start
    if insert_at is None:
        raise ValueError("JPEG has no SOS segment")
    return data[:insert_at] + standard_dht_segments() + data[insert_at:]
