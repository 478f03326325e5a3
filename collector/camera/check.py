"""Pure. Does a baseline grayscale JPEG's entropy data hold exactly the blocks its header
declares? A Huffman walk (in C; ``scan_entropy_py`` is its Python reference), no IDCT."""

from __future__ import annotations

import struct
from array import array
from dataclasses import dataclass
from enum import StrEnum

from formats.jpeg import SOS, iter_segments

try:
    from collector.camera import _jpegscan
except ImportError as err:  # a source tree whose extension was never compiled
    raise ImportError(
        "collector.camera._jpegscan (the C Huffman walk, collector/camera/_jpegscan.c) is not "
        "built: run `make check` or `.venv/bin/pip install -e '.[test]'` to compile it (needs "
        "gcc and the Python headers: scripts/install-system-deps.sh)"
    ) from err

_LOOKUP_BITS = 16


class ScanResult(StrEnum):
    COMPLETE = "complete"  # exactly the declared blocks
    SHORT = "short"  # the data ends before the last block
    INVALID = "invalid"  # a bit pattern that is no Huffman code, or a run past 64 coefficients
    EXTRA = "extra"  # whole bytes left after the last block (frames merged)
    UNSUPPORTED = "unsupported"  # not a single-component baseline JPEG: cannot tell


# _jpegscan.walk's return codes, in order
_WALK_RESULTS = (ScanResult.COMPLETE, ScanResult.SHORT, ScanResult.INVALID, ScanResult.EXTRA)


@dataclass(frozen=True, slots=True)
class HuffmanTables:
    """What the walk needs from a header: 16-bit prefix -> ``length << 8 | symbol`` (0 = no
    code) for the scan's DC and AC tables (65 536 native uint16 each), and the block count."""

    dc: array[int]
    ac: array[int]
    blocks: int


def _lookup(counts: bytes, symbols: bytes) -> array[int]:
    """16-bit prefix -> ``length << 8 | symbol`` (0 = no code)."""
    size = 1 << _LOOKUP_BITS
    table = array("H", bytes(2 * size))
    code = 0
    k = 0
    for length in range(1, 17):
        for _ in range(counts[length - 1]):
            entry = length << 8 | symbols[k]
            start = code << (_LOOKUP_BITS - length)
            stop = min(start + (1 << (_LOOKUP_BITS - length)), size)
            if start < stop:  # more codes than the length allows: the rest never match
                table[start:stop] = array("H", [entry]) * (stop - start)
            code += 1
            k += 1
        code <<= 1
    return table


_TABLE_CACHE: dict[bytes, HuffmanTables | None] = {}


def parse_tables(header: bytes) -> HuffmanTables | None:
    """The scan's Huffman tables and block count, or None when unsupported (cached per header).

    Raises IndexError, struct.error or ValueError on a damaged header (e.g. a DHT short of its
    symbols).
    """
    cached = _TABLE_CACHE.get(header)
    if cached is not None or header in _TABLE_CACHE:
        return cached
    tables: dict[tuple[int, int], array[int]] = {}
    size: tuple[int, int] | None = None
    selectors: tuple[int, int] | None = None
    for marker, offset, end in iter_segments(header):
        body = header[offset + 4 : end]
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
        elif marker == SOS and body[0] == 1:
            selectors = (body[2] >> 4, body[2] & 0x0F)
    result = None
    if size is not None and selectors is not None:
        dc, ac = tables.get((0, selectors[0])), tables.get((1, selectors[1]))
        if dc is not None and ac is not None:
            result = HuffmanTables(dc, ac, size[0] * size[1])
    if len(_TABLE_CACHE) < 16:
        _TABLE_CACHE[header] = result
    return result


def _tables_or_none(header: bytes) -> HuffmanTables | None:
    try:
        return parse_tables(header)
    except (IndexError, struct.error, ValueError):  # a damaged header (a DHT short of symbols)
        return None


def scan_entropy(header: bytes, entropy: bytes) -> ScanResult:
    """Walk ``entropy`` (byte-stuffed, as on the wire) with the Huffman tables of ``header``."""
    tables = _tables_or_none(header)
    if tables is None:
        return ScanResult.UNSUPPORTED
    return _WALK_RESULTS[_jpegscan.walk(tables.dc, tables.ac, tables.blocks, entropy)]


def scan_entropy_py(header: bytes, entropy: bytes) -> ScanResult:
    """:func:`scan_entropy` in Python: the reference the C walk is tested against."""
    tables = _tables_or_none(header)
    if tables is None:
        return ScanResult.UNSUPPORTED
    return walk_py(tables, entropy)


def walk_py(tables: HuffmanTables, entropy: bytes) -> ScanResult:
    """The Huffman walk in Python, step for step what ``_jpegscan.walk`` does."""
    dc, ac = tables.dc, tables.ac
    data = entropy.replace(b"\xff\x00", b"\xff") + b"\x00\x00\x00"
    total_bits = (len(data) - 3) * 8
    pos = 0
    for _ in range(tables.blocks):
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
