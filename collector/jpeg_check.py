"""Pure. Does a baseline grayscale JPEG's entropy data hold exactly the blocks its header declares?

OpenCV (libjpeg) decodes a JPEG whose entropy data is cut short or starts in the middle anyway:
it prints "Corrupt JPEG data: premature end of data segment" and fills the rest with grey, and
says nothing to the caller. The first body of a TCP connection can be such a fragment (a client
joining mid-frame, aideck-stream.md §1.4), so the decoder checks it here: the Huffman codes are
walked (no IDCT) block by block, and the data is complete when exactly
``ceil(w/8) × ceil(h/8)`` blocks end within the last byte (GAP8 pads with 0-bits, libjpeg with
1-bits: both accepted). A 324×244 frame (1271 blocks) takes ~20–40 ms in Python, so it is only
used where the structure cannot tell (the headerless first frame of a connection).
"""

from __future__ import annotations

import struct
from enum import StrEnum

_LOOKUP_BITS = 16


class ScanResult(StrEnum):
    COMPLETE = "complete"  # exactly the declared blocks
    SHORT = "short"  # the data ends before the last block
    INVALID = "invalid"  # a bit pattern that is no Huffman code, or a run past 64 coefficients
    EXTRA = "extra"  # whole bytes left after the last block (frames merged)
    UNSUPPORTED = "unsupported"  # not a single-component baseline JPEG: cannot tell


def _lookup(counts: bytes, symbols: bytes) -> list[int]:
    """16-bit prefix -> ``length << 8 | symbol`` (0 = no code)."""
    table = [0] * (1 << _LOOKUP_BITS)
    code = 0
    k = 0
    for length in range(1, 17):
        for _ in range(counts[length - 1]):
            entry = length << 8 | symbols[k]
            start = code << (_LOOKUP_BITS - length)
            span = 1 << (_LOOKUP_BITS - length)
            table[start : start + span] = [entry] * span
            code += 1
            k += 1
        code <<= 1
    return table


_TABLE_CACHE: dict[bytes, tuple[list[int], list[int], int, int] | None] = {}


def _parse_header(header: bytes) -> tuple[list[int], list[int], int, int] | None:
    """(DC lookup, AC lookup, block columns, block rows) or None when unsupported."""
    cached = _TABLE_CACHE.get(header)
    if cached is not None or header in _TABLE_CACHE:
        return cached
    tables: dict[tuple[int, int], list[int]] = {}
    size: tuple[int, int] | None = None
    selectors: tuple[int, int] | None = None
    pos = 2
    while pos + 4 <= len(header):
        marker = header[pos + 1]
        (length,) = struct.unpack_from(">H", header, pos + 2)
        body = header[pos + 4 : pos + 2 + length]
        if marker == 0xC4:
            i = 0
            while i + 17 <= len(body):
                klass, ident = body[i] >> 4, body[i] & 0x0F
                counts = body[i + 1 : i + 17]
                n = sum(counts)
                tables[(klass, ident)] = _lookup(counts, body[i + 17 : i + 17 + n])
                i += 17 + n
        elif marker == 0xC0:
            height, width, components = struct.unpack_from(">HHB", body, 1)
            if components != 1:
                break
            size = ((width + 7) // 8, (height + 7) // 8)
        elif marker in (0xC1, 0xC2, 0xC3, 0xDD):
            break  # extended/progressive/lossless or restart intervals: not checked here
        elif marker == 0xDA:
            if body[0] == 1:
                selectors = (body[2] >> 4, body[2] & 0x0F)
            break
        pos += 2 + length
    result = None
    if size is not None and selectors is not None:
        dc, ac = tables.get((0, selectors[0])), tables.get((1, selectors[1]))
        if dc is not None and ac is not None:
            result = (dc, ac, size[0], size[1])
    if len(_TABLE_CACHE) < 16:
        _TABLE_CACHE[header] = result
    return result


def scan_entropy(header: bytes, entropy: bytes) -> ScanResult:
    """Walk ``entropy`` (byte-stuffed, as on the wire) with the Huffman tables of ``header``."""
    try:
        parsed = _parse_header(header)
    except (IndexError, struct.error):  # a damaged header (e.g. a DHT short of its symbols)
        return ScanResult.UNSUPPORTED
    if parsed is None:
        return ScanResult.UNSUPPORTED
    dc, ac, columns, rows = parsed
    data = entropy.replace(b"\xff\x00", b"\xff") + b"\x00\x00\x00"
    total_bits = (len(data) - 3) * 8
    pos = 0
    for _ in range(columns * rows):
        for k_table in (dc, ac):
            k = 0 if k_table is dc else 1
            while True:
                if pos >= total_bits:
                    return ScanResult.SHORT
                i = pos >> 3
                window = (data[i] << 16 | data[i + 1] << 8 | data[i + 2]) >> (8 - (pos & 7))
                entry = k_table[window & 0xFFFF]
                if entry == 0:
                    return ScanResult.INVALID
                pos += entry >> 8
                symbol = entry & 0xFF
                if k_table is dc:
                    pos += symbol  # the DC difference's magnitude bits
                    break
                run, bits = symbol >> 4, symbol & 0x0F
                if bits == 0:
                    if run != 15:
                        break  # end of block
                    k += 16
                else:
                    k += run
                    pos += bits
                    k += 1
                if k > 64:
                    return ScanResult.INVALID
                if k == 64:
                    break
    if pos > total_bits:
        return ScanResult.SHORT
    return ScanResult.EXTRA if total_bits - pos >= 8 else ScanResult.COMPLETE
