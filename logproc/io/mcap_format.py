"""The MCAP record layout: opcodes, record heads, field readers, chunk decompression, and
the records of a chunk one by one."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from logproc.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_DATA_END = 0x0F
OP_METADATA = 0x0C
MSG_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
REC_HEAD = struct.Struct("<BQ")
CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed_size, uncompressed_crc
#: Records of the summary section: schema, channel, chunk index, attachment index, statistics,
#: metadata index, summary offset.
SUMMARY_OPS = frozenset((0x03, 0x04, 0x08, 0x0A, 0x0B, 0x0D, 0x0E))


@dataclass
class ChunkRef:
    """Where a chunk lies and what it spans (from a chunk index, or met during a scan)."""

    start_ns: int
    end_ns: int
    offset: int  # file offset of the chunk record's opcode
    length: int  # whole record length (opcode + length + content)
    channel_ids: frozenset[int] | None  # None: unknown (no message index)
    message_index_offsets: dict[int, int]
    message_index_length: int


def read_str(buf: memoryview, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    return bytes(buf[off : off + n]).decode("utf-8", "replace"), off + n


def read_bytes(buf: memoryview, off: int, width: str = "I") -> tuple[bytes, int]:
    (n,) = struct.unpack_from("<" + width, buf, off)
    off += struct.calcsize(width)
    return bytes(buf[off : off + n]), off + n


def read_str_map(buf: memoryview, off: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    end = off + n
    out: dict[str, str] = {}
    while off < end:
        key, off = read_str(buf, off)
        value, off = read_str(buf, off)
        out[key] = value
    return out, end


def decompress(
    compression: str, data: bytes | memoryview, size: int, *, partial: bool
) -> bytes | memoryview:
    """Chunk records -> bytes; with ``partial``, as much as a cut-off stream gives."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        if partial:
            return bytes(zstandard.ZstdDecompressor().decompressobj().decompress(data))
        return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    if compression == "lz4":
        import lz4.frame

        if partial:
            return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
        return bytes(lz4.frame.decompress(data))
    raise RecordingError(f"unsupported MCAP chunk compression {compression!r}")


def parsed_messages(plain: bytes | memoryview) -> set[tuple[int, int]]:
    """(channel id, log_time) of every message record that parses in a chunk's records."""
    out: set[tuple[int, int]] = set()
    for opcode, rec in Records(memoryview(plain)):
        if opcode == OP_MESSAGE and len(rec) >= MSG_HEAD.size:
            cid, _seq, log_time, _pub = MSG_HEAD.unpack_from(rec, 0)
            out.add((cid, log_time))
    return out


def _iter_records(buf: memoryview) -> Iterator[tuple[int, memoryview]]:
    """(opcode, content) of each complete record in a chunk's records; stops at a cut-off one."""
    return iter(Records(buf))


class Records:
    """(opcode, content) of each complete record; after iterating, ``damaged`` says why the
    records ended before the buffer did (a record running past the end), else ``""``."""

    def __init__(self, buf: memoryview) -> None:
        self.buf = buf
        self.damaged = ""

    def __iter__(self) -> Iterator[tuple[int, memoryview]]:
        buf, off, n = self.buf, 0, len(self.buf)
        while off + 9 <= n:
            opcode, length = REC_HEAD.unpack_from(buf, off)
            end = off + 9 + length
            if end > n:
                break
            yield opcode, buf[off + 9 : end]
            off = end
        if off != n:
            self.damaged = f"a record at byte {off} of the chunk runs past its end"


def looks_like_mcap(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            return f.read(8) == MAGIC
    except OSError:
        return False
