"""MCAP reader: chunk by chunk in log_time order, tolerant of truncated files and bad chunks.

An intact file is read through its summary (chunk indexes, statistics): chunks are visited in
``message_start_time`` order and their messages merged with a small heap, so memory holds only
the chunks whose time ranges overlap. A file without a readable footer/summary (truncated, e.g.
the recorder died) is scanned linearly: every complete record is used, the last partial chunk
is decompressed as far as it goes, and the loss is counted (compare ``mcap recover``).
"""

from __future__ import annotations

import heapq
import struct
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from logproc.errors import RecordingError
from logproc.io._ros import normalize_msgtype
from logproc.io.base import ChannelInfo, RawMessage, ReadReport

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER = 0x01
_OP_FOOTER = 0x02
_OP_SCHEMA = 0x03
_OP_CHANNEL = 0x04
_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_OP_MESSAGE_INDEX = 0x07
_OP_DATA_END = 0x0F
_OP_METADATA = 0x0C
_MSG_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_REC_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed_size, uncompressed_crc
#: Records of the summary section: schema, channel, chunk index, attachment index, statistics,
#: metadata index, summary offset.
_SUMMARY_OPS = frozenset((0x03, 0x04, 0x08, 0x0A, 0x0B, 0x0D, 0x0E))


@dataclass
class _ChunkRef:
    """Where a chunk lies and what it spans (from a chunk index, or met during a scan)."""

    start_ns: int
    end_ns: int
    offset: int  # file offset of the chunk record's opcode
    length: int  # whole record length (opcode + length + content)
    channel_ids: frozenset[int] | None  # None: unknown (no message index)
    message_index_offsets: dict[int, int]
    message_index_length: int


def _read_str(buf: memoryview, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    return bytes(buf[off : off + n]).decode("utf-8", "replace"), off + n


def _read_bytes(buf: memoryview, off: int, width: str = "I") -> tuple[bytes, int]:
    (n,) = struct.unpack_from("<" + width, buf, off)
    off += struct.calcsize(width)
    return bytes(buf[off : off + n]), off + n


def _read_str_map(buf: memoryview, off: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    end = off + n
    out: dict[str, str] = {}
    while off < end:
        key, off = _read_str(buf, off)
        value, off = _read_str(buf, off)
        out[key] = value
    return out, end


def _decompress(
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


class McapSource:
    """A :class:`~logproc.io.base.Source` for one ``.mcap`` file."""

    kind = "mcap"

    def __init__(self, path: Path, *, validate_crcs: bool = True) -> None:
        self.path = path
        # On by default: a bit flip in a chunk decodes as a clean, wrong image otherwise.
        self.validate_crcs = validate_crcs
        self.report = ReadReport()
        self._file: IO[bytes] = path.open("rb")
        self._size = path.stat().st_size
        self._schemas: dict[int, tuple[str, str, bytes]] = {}
        self._channels: dict[int, ChannelInfo] = {}
        self._chunks: list[_ChunkRef] = []
        self._counts: dict[int, int] | None = None
        self._stats: dict[int, tuple[int, int | None, int | None]] | None = None
        self._metadata: dict[str, dict[str, str]] = {}
        self._metadata_offsets: list[int] = []
        self._top_level_messages = False
        self._bad_chunks: set[int] = set()
        self._scanned = False
        self._scan_end = 0  # where the scan stopped: top-level messages lie before it
        self.profile = ""
        self.library = ""
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        try:
            self._open()
        except RecordingError:
            self._file.close()
            raise
        except (OSError, struct.error, ValueError, UnicodeDecodeError) as err:
            self._file.close()
            raise RecordingError(f"cannot read MCAP: {err}", path=path) from err

    # -- opening --------------------------------------------------------------------------

    def _read_at(self, offset: int, n: int) -> bytes:
        n = min(n, self._size - offset)  # a damaged length must not allocate past the file
        if n <= 0 or offset < 0:
            return b""
        self._file.seek(offset)
        return self._file.read(n)

    def _open(self) -> None:
        head = self._read_at(0, 8)
        if head != MAGIC:
            raise RecordingError("not an MCAP file (bad magic)", path=self.path)
        self._read_header()
        if not self._read_summary():
            self._scan()

    def _read_header(self) -> None:
        raw = self._read_at(8, 9)
        if len(raw) < 9:
            return
        opcode, length = _REC_HEAD.unpack(raw)
        if opcode != _OP_HEADER:
            return
        buf = memoryview(self._read_at(17, min(length, 1 << 16)))
        try:
            self.profile, off = _read_str(buf, 0)
            self.library, _ = _read_str(buf, off)
        except struct.error:
            pass

    def _read_summary(self) -> bool:
        """Use the footer and summary section; False when there are none (truncated file)."""
        footer_len = 1 + 8 + 8 + 8 + 4
        if self._size < 8 + footer_len + 8:
            return False
        footer_at = self._size - footer_len - 8
        tail = self._read_at(footer_at, footer_len + 8)
        if tail[-8:] != MAGIC or tail[0] != _OP_FOOTER:
            return False
        summary_start, _summary_offset_start, crc = struct.unpack_from("<QQI", tail, 9)
        if summary_start == 0:
            return False  # no summary: scan (the file is complete, nothing is lost)
        if not 8 <= summary_start <= footer_at:
            self.report.summary_damaged = True
            return False
        summary = self._read_at(summary_start, footer_at - summary_start)
        if crc and zlib.crc32(tail[:1 + 8 + 8 + 8], zlib.crc32(summary)) != crc:
            self.report.summary_damaged = True
            return False
        try:
            return self._parse_summary(memoryview(summary))
        except (struct.error, ValueError, UnicodeDecodeError):
            self.report.summary_damaged = True
            self._schemas, self._channels, self._chunks = {}, {}, []
            self._metadata_offsets = []
            return False

    def _parse_summary(self, buf: memoryview) -> bool:
        off = 0
        counts: dict[int, int] | None = None
        while off + 9 <= len(buf):
            opcode, length = _REC_HEAD.unpack_from(buf, off)
            body = buf[off + 9 : off + 9 + length]
            off += 9 + length
            if opcode == _OP_SCHEMA:
                self._add_schema(body)
            elif opcode == _OP_CHANNEL:
                self._add_channel(body)
            elif opcode == 0x08:  # chunk index
                self._chunks.append(self._parse_chunk_index(body))
            elif opcode == 0x0B:  # statistics
                counts = self._parse_statistics(body)
            elif opcode == 0x0D:  # metadata index
                (moff,) = struct.unpack_from("<Q", body, 0)
                self._metadata_offsets.append(moff)
        if not self._chunks and not self._channels:
            return False
        self._counts = counts
        if not self._chunks:
            # An unchunked file: messages sit in the data section; scan for them.
            return False
        self._chunks.sort(key=lambda c: (c.start_ns, c.offset))
        return True

    def _parse_chunk_index(self, body: memoryview) -> _ChunkRef:
        start, end, chunk_offset, chunk_length = struct.unpack_from("<QQQQ", body, 0)
        (map_len,) = struct.unpack_from("<I", body, 32)
        off = 36
        offsets: dict[int, int] = {}
        for _ in range(map_len // 10):
            cid, moff = struct.unpack_from("<HQ", body, off)
            offsets[cid] = moff
            off += 10
        (mi_len,) = struct.unpack_from("<Q", body, off)
        return _ChunkRef(
            start_ns=start,
            end_ns=end,
            offset=chunk_offset,
            length=chunk_length,
            channel_ids=frozenset(offsets) if offsets else None,
            message_index_offsets=offsets,
            message_index_length=mi_len,
        )

    @staticmethod
    def _parse_statistics(body: memoryview) -> dict[int, int]:
        # message_count u64, schema u16, channel u32, attachment u32, metadata u32, chunk u32,
        # start u64, end u64, then the channel message counts map<u16, u64>.
        (map_len,) = struct.unpack_from("<I", body, 8 + 2 + 4 * 4 + 16)
        off = 8 + 2 + 4 * 4 + 16 + 4
        counts: dict[int, int] = {}
        for _ in range(map_len // 10):
            cid, n = struct.unpack_from("<HQ", body, off)
            counts[cid] = n
            off += 10
        return counts

    def _add_schema(self, body: memoryview) -> None:
        (sid,) = struct.unpack_from("<H", body, 0)
        name, off = _read_str(body, 2)
        encoding, off = _read_str(body, off)
        data, _ = _read_bytes(body, off)
        self._schemas[sid] = (name, encoding, data)

    def _add_channel(self, body: memoryview) -> None:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, off = _read_str(body, 4)
        encoding, off = _read_str(body, off)
        meta, _ = _read_str_map(body, off)
        if cid in self._channels:
            return
        name, schema_encoding, data = self._schemas.get(sid, ("", "", b""))
        self._channels[cid] = ChannelInfo(
            id=cid,
            topic=topic,
            msgtype=normalize_msgtype(name) if name else "",
            message_encoding=encoding,
            schema_name=name,
            schema_encoding=schema_encoding,
            schema_data=data,
            metadata=meta,
        )

    # -- the linear scan (truncated or unindexed files) ----------------------------------

    def _scan(self) -> None:
        """Walk the data section record by record; note chunks, channels, metadata, losses."""
        self._scanned = True
        counts: dict[int, int] = {}
        firsts: dict[int, int] = {}
        lasts: dict[int, int] = {}
        recovered = 0
        msg_bytes = 0
        complete = False
        note = ""
        lost = 0
        off = 8
        damaged = False
        # Skip the header record.
        while True:
            raw = self._read_at(off, 9)
            if len(raw) < 9:
                note = f"file ends inside a record header at byte {off} of {self._size}"
                break
            opcode, length = _REC_HEAD.unpack(raw)
            body_off = off + 9
            if opcode in (_OP_DATA_END, _OP_FOOTER) or opcode == 0x08 or opcode == 0x0B:
                if self._summary_follows(off):
                    complete = True
                elif not self._chunk_after(off):
                    complete = True  # the data ends here; what follows is a damaged summary
                    self.report.summary_damaged = True
                else:  # damaged bytes that only look like the end of the data
                    note = f"a damaged record (opcode 0x{opcode:02x}) at byte {off} ends the scan"
                    damaged = True
                break
            if opcode == 0 or 0x10 < opcode < 0x80:  # not an MCAP opcode (0x80-0xFF are private)
                note = f"a damaged record (opcode 0x{opcode:02x}) at byte {off} ends the scan"
                damaged = True
                break
            have = min(length, max(0, self._size - body_off))
            partial = have < length
            if opcode == _OP_CHUNK:
                body = self._read_at(body_off, have)
                ref, records, lost_here = self._scan_chunk(off, memoryview(body), length, partial)
                if ref is not None:
                    self._chunks.append(ref)
                for cid, log_time, size in records:
                    counts[cid] = counts.get(cid, 0) + 1
                    firsts[cid] = min(firsts.get(cid, log_time), log_time)
                    lasts[cid] = max(lasts.get(cid, log_time), log_time)
                    recovered += 1
                    msg_bytes += size
                if partial:
                    avg = msg_bytes / recovered if recovered else 0
                    lost = round(lost_here / avg) if avg else (1 if lost_here else 0)
                    note = (
                        f"the last chunk is cut off at byte {self._size}: "
                        f"{lost_here} of its uncompressed bytes missing"
                    )
                    break
            elif partial:
                note = f"the record at byte {off} runs past the end of the file ({self._size} bytes)"
                if opcode == _OP_MESSAGE:
                    lost = 1
                break
            else:
                rec = memoryview(self._read_at(body_off, length))
                try:
                    if opcode == _OP_SCHEMA:
                        self._add_schema(rec)
                    elif opcode == _OP_CHANNEL:
                        self._add_channel(rec)
                    elif opcode == _OP_MESSAGE:
                        cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(rec, 0)
                        self._top_level_messages = True
                        counts[cid] = counts.get(cid, 0) + 1
                        firsts[cid] = min(firsts.get(cid, log_time), log_time)
                        lasts[cid] = max(lasts.get(cid, log_time), log_time)
                        recovered += 1
                        msg_bytes += length
                    elif opcode == _OP_METADATA:
                        self._metadata_offsets.append(off)
                except (struct.error, ValueError, UnicodeDecodeError) as err:
                    note = f"a damaged record at byte {off} ends the scan ({err})"
                    damaged = True
                    lost = 1
                    break
            off = body_off + length
        self._scan_end = off
        self._stats = {cid: (n, firsts.get(cid), lasts.get(cid)) for cid, n in counts.items()}
        for cid in self._channels:
            self._stats.setdefault(cid, (0, None, None))
        self._counts = {cid: s[0] for cid, s in self._stats.items()}
        self._chunks.sort(key=lambda c: (c.start_ns, c.offset))
        if complete and self._size >= 16 and self._read_at(self._size - 8, 8) != MAGIC:
            self.report.notes.append("the summary section is cut off (every message was read)")
        if not complete:
            self.report.truncated = True
            self.report.damaged = damaged
            self.report.truncation_note = note or "no footer"
            self.report.recovered_messages = recovered
            self.report.lost_messages = lost
            self.report.lost_estimated = True

    def _summary_follows(self, off: int) -> bool:
        """The records from ``off`` are a data-end record, summary records and the footer
        (the summary may be cut off): the data section really ends at ``off``."""
        pos, first = off, True
        while pos + 9 <= self._size:
            opcode, length = _REC_HEAD.unpack(self._read_at(pos, 9))
            end = pos + 9 + length
            if opcode == _OP_FOOTER:
                return bool(length == 20 and end + 8 == self._size)
            if first and opcode == _OP_DATA_END:
                if length != 4:
                    return False
            elif opcode not in _SUMMARY_OPS:
                return False
            if end > self._size:
                return not first and bool(length < 1 << 32)  # a summary cut off in its last record
            pos, first = end, False
        return not first or pos == self._size

    def _chunk_after(self, off: int) -> bool:
        """A chunk record lies somewhere after ``off``: the data section goes on."""
        window = 1 << 20
        pos = off + 1
        while pos < self._size:
            buf = self._read_at(pos, window)
            i = buf.find(b"\x06")
            while i != -1:
                if self._looks_like_chunk(pos + i):
                    return True
                i = buf.find(b"\x06", i + 1)
            pos += window
        return False

    def _looks_like_chunk(self, off: int) -> bool:
        """A consistent chunk record header at ``off`` (its lengths add up, a known compression)."""
        head = self._read_at(off, 9 + _CHUNK_HEAD.size + 4 + 4 + 8)
        if len(head) < 9 + _CHUNK_HEAD.size + 4:
            return False
        _op, length = _REC_HEAD.unpack_from(head, 0)
        start, end, _usize, _crc = _CHUNK_HEAD.unpack_from(head, 9)
        (n,) = struct.unpack_from("<I", head, 9 + _CHUNK_HEAD.size)
        name_at = 9 + _CHUNK_HEAD.size + 4
        if n not in (0, 3, 4) or off + 9 + length > self._size or start > end:
            return False
        if bytes(head[name_at : name_at + n]) not in (b"", b"lz4", b"zstd") or len(head) < name_at + n + 8:
            return False
        (records,) = struct.unpack_from("<Q", head, name_at + n)
        return bool(records == length - (_CHUNK_HEAD.size + 4 + n + 8))

    def _scan_chunk(
        self, offset: int, body: memoryview, length: int, partial: bool
    ) -> tuple[_ChunkRef | None, list[tuple[int, int, int]], int]:
        """(chunk ref, [(channel id, log_time, size)], uncompressed bytes lost)."""
        if len(body) < _CHUNK_HEAD.size + 4:
            return None, [], 0
        start, end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
        try:
            compression, off = _read_str(body, _CHUNK_HEAD.size)
            if off + 8 > len(body):
                return None, [], usize
            (rec_len,) = struct.unpack_from("<Q", body, off)
            data = bytes(body[off + 8 : off + 8 + rec_len])
            plain = _decompress(compression, data, usize, partial=partial)
            if self.validate_crcs and not partial and crc and zlib.crc32(plain) != crc:
                self.report.crc_errors += 1
                raise ValueError("chunk CRC mismatch")
        except Exception as err:  # a damaged chunk is skipped and counted, the scan goes on
            self.report.corrupt_chunks += 1
            self.report.lost_messages += 1  # at least one; an unindexed chunk has no count
            self.report.notes.append(f"chunk at byte {offset} unreadable ({err}): skipped")
            return None, [], usize
        records: list[tuple[int, int, int]] = []
        cids: set[int] = set()
        recs = _Records(memoryview(plain))
        try:
            for opcode, rec in recs:
                if opcode == _OP_MESSAGE:
                    cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(rec, 0)
                    records.append((cid, log_time, len(rec)))
                    cids.add(cid)
                elif opcode == _OP_SCHEMA:
                    self._add_schema(rec)
                elif opcode == _OP_CHANNEL:
                    self._add_channel(rec)
        except (struct.error, ValueError, UnicodeDecodeError) as err:
            recs.damaged = str(err)
        if recs.damaged and not partial:
            self.report.corrupt_chunks += 1
            self.report.lost_messages += 1
            self.report.notes.append(f"chunk at byte {offset}: {recs.damaged}; the rest skipped")
        parsed = sum(9 + r[2] for r in records)
        lost_bytes = max(0, usize - parsed) if partial else 0
        ref = _ChunkRef(
            start_ns=start,
            end_ns=end,
            offset=offset,
            length=9 + length,
            channel_ids=frozenset(cids),
            message_index_offsets={},
            message_index_length=0,
        )
        return ref, records, lost_bytes

    # -- the Source protocol --------------------------------------------------------------

    def channels(self) -> Sequence[ChannelInfo]:
        return list(self._channels.values())

    def message_count(self) -> int:
        if self._counts is not None:
            return sum(self._counts.values())
        return sum(s[0] for s in self.topic_stats().values())

    def expected_count(self, channel_ids: set[int]) -> int | None:
        if self._scanned or not self._chunks:
            return None  # counted by the scan itself: nothing to check against
        if self._counts is None:
            if not all(c.message_index_offsets for c in self._chunks):
                return None
            counts = {cid: s[0] for cid, s in self.topic_stats().items()}
        else:
            counts = self._counts
        return sum(counts.get(cid, 0) for cid in channel_ids)

    def topic_stats(self) -> dict[int, tuple[int, int | None, int | None]]:
        if self._stats is None:
            self._stats = self._stats_from_indexes()
        return self._stats

    def _stats_from_indexes(self) -> dict[int, tuple[int, int | None, int | None]]:
        """Per-channel first/last log_time from the message index records (no data read)."""
        firsts: dict[int, int] = {}
        lasts: dict[int, int] = {}
        counts: dict[int, int] = {}
        indexed = all(c.message_index_offsets for c in self._chunks)
        if not indexed:
            for msg in self.messages():
                cid = msg.channel.id
                counts[cid] = counts.get(cid, 0) + 1
                firsts.setdefault(cid, msg.log_time_ns)
                lasts[cid] = msg.log_time_ns
        else:
            for chunk in self._chunks:
                for cid, moff in chunk.message_index_offsets.items():
                    raw = self._read_at(moff, 9 + 2 + 4)
                    if len(raw) < 15:
                        continue
                    _op, _len, _cid, arr_len = struct.unpack("<BQHI", raw)
                    arr = self._read_at(moff + 15, arr_len)
                    n = len(arr) // 16
                    counts[cid] = counts.get(cid, 0) + n
                    if n:
                        times = [struct.unpack_from("<Q", arr, 16 * k)[0] for k in range(n)]
                        firsts[cid] = min(firsts.get(cid, times[0]), min(times))
                        lasts[cid] = max(lasts.get(cid, times[0]), max(times))
        if self._counts is not None:
            counts = {**counts, **self._counts}
        stats = {cid: (n, firsts.get(cid), lasts.get(cid)) for cid, n in counts.items()}
        for cid in self._channels:
            stats.setdefault(cid, (0, None, None))
        return stats

    def metadata(self) -> dict[str, dict[str, str]]:
        if not self._metadata:
            for moff in self._metadata_offsets:
                raw = self._read_at(moff, 9)
                if len(raw) < 9:
                    continue
                opcode, length = _REC_HEAD.unpack(raw)
                if opcode != _OP_METADATA:
                    continue
                body = memoryview(self._read_at(moff + 9, length))
                try:
                    name, off = _read_str(body, 0)
                    data, _ = _read_str_map(body, off)
                except struct.error:
                    continue
                self._metadata[name] = data
        return self._metadata

    def decoder(self, channel: ChannelInfo) -> Callable[[bytes], Any]:
        from logproc.io.decode import make_decoder

        dec = self._decoders.get(channel.id)
        if dec is None:
            dec = make_decoder(channel, self.path)
            self._decoders[channel.id] = dec
        return dec

    def typestore_for(self, channel: ChannelInfo) -> Any:
        """A rosbags typestore with the channel's schema types (cdr / ros1 channels)."""
        from logproc.io.decode import _ros_store_for

        return _ros_store_for(channel.msgtype, channel.schema_encoding, channel.schema_data)

    def messages(
        self,
        channel_ids: set[int] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]:
        if self._top_level_messages:
            yield from self._top_level(channel_ids, start_ns, end_ns)
            return
        lo = -1 if start_ns is None else start_ns
        hi = 1 << 64 if end_ns is None else end_ns
        heap: list[tuple[int, int, int, RawMessage]] = []
        for k, chunk in enumerate(self._chunks):
            if chunk.end_ns < lo or chunk.start_ns >= hi:
                continue
            if (
                channel_ids is not None
                and chunk.channel_ids is not None
                and not (chunk.channel_ids & channel_ids)
            ):
                continue
            # Everything logged before this chunk starts can go out now.
            while heap and heap[0][0] < chunk.start_ns:
                yield heapq.heappop(heap)[3]
            for i, msg in enumerate(self._chunk_messages(chunk, channel_ids, lo, hi)):
                heapq.heappush(heap, (msg.log_time_ns, k, i, msg))
        while heap:
            yield heapq.heappop(heap)[3]

    def _chunk_plain(self, chunk: _ChunkRef) -> tuple[bytes | memoryview, bool]:
        """The chunk's uncompressed records and whether the chunk is cut off; raises on
        a chunk that is not one, cannot be decompressed or fails its CRC."""
        raw = self._read_at(chunk.offset, chunk.length)
        partial = len(raw) < chunk.length
        if len(raw) < 9 + _CHUNK_HEAD.size + 4 or raw[0] != _OP_CHUNK:
            raise ValueError("no chunk record at its indexed offset")
        (length,) = struct.unpack_from("<Q", raw, 1)
        if 9 + length != chunk.length:
            raise ValueError("chunk length differs from its index")
        body = memoryview(raw)[9:]
        _start, _end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
        compression, off = _read_str(body, _CHUNK_HEAD.size)
        (rec_len,) = struct.unpack_from("<Q", body, off)
        if not partial and off + 8 + rec_len > len(body):
            raise ValueError("chunk records run past the chunk")
        plain = _decompress(compression, body[off + 8 : off + 8 + rec_len], usize, partial=partial)
        if not partial and len(plain) != usize:
            raise ValueError(f"chunk decompresses to {len(plain)} bytes, not {usize}")
        if self.validate_crcs and not partial and crc and zlib.crc32(plain) != crc:
            self.report.crc_errors += 1
            raise ValueError("chunk CRC mismatch")
        return plain, partial

    def _chunk_messages(
        self, chunk: _ChunkRef, channel_ids: set[int] | None, lo: int, hi: int
    ) -> list[RawMessage]:
        try:
            plain, partial = self._chunk_plain(chunk)
        except Exception as err:  # any damage inside a chunk is that chunk's loss, counted
            if not self.report.truncated:
                self._count_corrupt_chunk(chunk, err)
            return []
        out: list[RawMessage] = []
        channels = self._channels
        records = _Records(memoryview(plain))
        try:
            for opcode, rec in records:
                if opcode == _OP_MESSAGE:
                    cid, seq, log_time, pub = _MSG_HEAD.unpack_from(rec, 0)
                    if channel_ids is not None and cid not in channel_ids:
                        continue
                    if log_time < lo or log_time >= hi:
                        continue
                    channel = channels.get(cid)
                    if channel is None:
                        self.report.corrupt_messages += 1
                        continue
                    out.append(RawMessage(channel, bytes(rec[_MSG_HEAD.size :]), log_time, pub, seq))
                elif opcode == _OP_SCHEMA:
                    self._add_schema(rec)
                elif opcode == _OP_CHANNEL:
                    self._add_channel(rec)
        except (struct.error, ValueError, UnicodeDecodeError) as err:
            records.damaged = f"damaged record ({err})"
        if records.damaged and not partial and not self.report.truncated:
            self._count_corrupt_chunk(chunk, ValueError(records.damaged), _parsed(plain))
        return out

    def _count_corrupt_chunk(
        self, chunk: _ChunkRef, err: Exception, have: set[tuple[int, int]] | None = None
    ) -> None:
        """Count the chunk's messages (from its message index) less those read (``have``),
        once per chunk however often it is read."""
        if chunk.offset in self._bad_chunks:
            return
        self._bad_chunks.add(chunk.offset)
        have = have or set()
        lost = 0
        for cid, moff in chunk.message_index_offsets.items():
            head = self._read_at(moff, 15)
            if len(head) < 15 or head[0] != _OP_MESSAGE_INDEX:
                continue
            (n,) = struct.unpack_from("<I", head, 11)
            arr = self._read_at(moff + 15, min(n, 16 * (1 << 24)))
            times = [struct.unpack_from("<Q", arr, 16 * k)[0] for k in range(len(arr) // 16)]
            times = [t for t in times if (cid, t) not in have]
            lost += len(times)
            self.report.lost_log_times.setdefault(cid, []).extend(times)
        self.report.corrupt_chunks += 1
        self.report.lost_messages += lost
        self.report.notes.append(f"chunk at byte {chunk.offset} unreadable ({err}): skipped")

    def _top_level(
        self, channel_ids: set[int] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[RawMessage]:
        """Messages outside chunks (unchunked files), in file order."""
        off = 8
        while off + 9 <= min(self._size, self._scan_end):
            opcode, length = _REC_HEAD.unpack(self._read_at(off, 9))
            if opcode in (_OP_DATA_END, _OP_FOOTER) or opcode == 0 or 0x10 < opcode < 0x80:
                return
            if off + 9 + length > self._size:
                return
            if opcode == _OP_MESSAGE:
                rec = self._read_at(off + 9, length)
                if len(rec) < _MSG_HEAD.size:
                    return  # the scan at open counted this damage
                cid, seq, log_time, pub = _MSG_HEAD.unpack_from(rec, 0)
                ok = channel_ids is None or cid in channel_ids
                ok = ok and (start_ns is None or log_time >= start_ns)
                ok = ok and (end_ns is None or log_time < end_ns)
                if ok and cid in self._channels:
                    yield RawMessage(self._channels[cid], rec[_MSG_HEAD.size :], log_time, pub, seq)
            elif opcode == _OP_CHUNK:
                ref = next((c for c in self._chunks if c.offset == off), None)
                if ref is not None:
                    lo = -1 if start_ns is None else start_ns
                    hi = 1 << 64 if end_ns is None else end_ns
                    yield from sorted(
                        self._chunk_messages(ref, channel_ids, lo, hi),
                        key=lambda m: m.log_time_ns,
                    )
            off += 9 + length

    def close(self) -> None:
        self._file.close()


def _parsed(plain: bytes | memoryview) -> set[tuple[int, int]]:
    """(channel id, log_time) of every message record that parses in a chunk's records."""
    out: set[tuple[int, int]] = set()
    for opcode, rec in _Records(memoryview(plain)):
        if opcode == _OP_MESSAGE and len(rec) >= _MSG_HEAD.size:
            cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(rec, 0)
            out.add((cid, log_time))
    return out


def _iter_records(buf: memoryview) -> Iterator[tuple[int, memoryview]]:
    """(opcode, content) of each complete record in a chunk's records; stops at a cut-off one."""
    return iter(_Records(buf))


class _Records:
    """(opcode, content) of each complete record; after iterating, ``damaged`` says why the
    records ended before the buffer did (a record running past the end), else ``""``."""

    def __init__(self, buf: memoryview) -> None:
        self.buf = buf
        self.damaged = ""

    def __iter__(self) -> Iterator[tuple[int, memoryview]]:
        buf, off, n = self.buf, 0, len(self.buf)
        while off + 9 <= n:
            opcode, length = _REC_HEAD.unpack_from(buf, off)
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


__all__ = ["MAGIC", "McapSource", "looks_like_mcap"]
