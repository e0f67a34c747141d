"""MCAP chunk checksums: reading a chunk record's CRC field, verifying it, writing it.

An MCAP chunk record (opcode 0x06) holds ``message_start_time u64, message_end_time u64,
uncompressed_size u64, uncompressed_crc u32, compression (u32 length + bytes),
records (u64 length + bytes)``; the CRC is the CRC-32 of the *uncompressed* records, 0 when
the writer did not compute it. rosbags' reader checks a non-zero CRC when it reads a chunk
("Chunk checksum mismatch") but does not say which chunk; :func:`chunk_crc_errors` finds
the chunks (and their message time ranges) for the error message. rosbags' writer leaves the
CRC at 0, so :class:`gvfrl.bags.writer.BagWriter` fills it in afterwards
(:func:`write_chunk_crcs`, in place: no offset changes).
"""

from __future__ import annotations

import struct
import sys
from binascii import crc32
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

__all__ = ["MAGIC", "ChunkRecord", "mcap_files", "iter_chunks", "chunk_crc_errors", "write_chunk_crcs"]

MAGIC = b"\x89MCAP0\r\n"
_FOOTER = 0x02
_CHUNK = 0x06


@dataclass
class ChunkRecord:
    """One chunk record: its file offset, message time range (ns), the CRC field's offset and
    value, the compression and where its records lie."""

    offset: int
    start_ns: int
    end_ns: int
    uncompressed_size: int
    crc: int
    crc_offset: int
    compression: str
    data_offset: int
    data_size: int


def mcap_files(bag) -> list[Path]:
    """The ``.mcap`` files of a ROS2 bag folder (none for other bags)."""
    p = Path(bag)
    return sorted(p.glob("*.mcap")) if p.is_dir() else []


def iter_chunks(buf: bytes) -> Iterator[ChunkRecord]:
    """The chunk records of an MCAP file's bytes, in file order (stops at the footer or at the
    first record that does not fit)."""
    if buf[:8] != MAGIC:
        return
    pos = 8
    while pos + 9 <= len(buf):
        op = buf[pos]
        (size,) = struct.unpack_from("<Q", buf, pos + 1)
        body = pos + 9
        if op == _FOOTER or body + size > len(buf):
            return
        if op == _CHUNK and size >= 40:
            start, end, usize, crc, clen = struct.unpack_from("<QQQII", buf, body)
            comp_end = body + 32 + clen
            if comp_end + 8 <= body + size:
                (dsize,) = struct.unpack_from("<Q", buf, comp_end)
                comp = buf[body + 32:comp_end].decode("utf-8", "replace")
                yield ChunkRecord(pos, start, end, usize, crc, body + 24, comp, comp_end + 8, dsize)
        pos = body + size


def _uncompressed(buf: bytes, c: ChunkRecord) -> bytes:
    data = buf[c.data_offset:c.data_offset + c.data_size]
    if c.compression == "":
        return data
    if c.compression == "zstd":
        if sys.version_info >= (3, 14):
            from compression import zstd
        else:
            from backports import zstd
        return zstd.decompress(data)
    if c.compression == "lz4":
        from lz4.frame import decompress

        return decompress(data)
    raise ValueError(f"unknown chunk compression {c.compression!r}")


def chunk_crc_errors(path) -> list[tuple[ChunkRecord, str]]:
    """The chunks of the MCAP file ``path`` whose non-zero CRC does not match their records
    (or that cannot be decompressed), each with the reason."""
    buf = Path(path).read_bytes()
    bad = []
    for c in iter_chunks(buf):
        if not c.crc:
            continue
        try:
            raw = _uncompressed(buf, c)
        except Exception as err:  # noqa: BLE001 - a damaged chunk's decompressor may raise anything
            bad.append((c, f"cannot decompress ({type(err).__name__}: {err})"))
            continue
        if len(raw) != c.uncompressed_size:
            bad.append((c, f"size {len(raw)} != {c.uncompressed_size}"))
        elif crc32(raw) != c.crc:
            bad.append((c, f"CRC32 {crc32(raw):08x} != {c.crc:08x}"))
    return bad


def write_chunk_crcs(path) -> int:
    """Fill in the CRC field of every chunk of the MCAP file ``path`` that has none; returns
    how many were written."""
    p = Path(path)
    buf = p.read_bytes()
    n = 0
    with p.open("r+b") as f:
        for c in iter_chunks(buf):
            if c.crc:
                continue
            f.seek(c.crc_offset)
            f.write(struct.pack("<I", crc32(_uncompressed(buf, c))))
            n += 1
    return n
