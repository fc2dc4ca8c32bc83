"""MCAP reader: chunk by chunk in log_time order, tolerant of truncated files and bad chunks.

An intact file is read through its summary (chunk indexes, statistics): chunks are visited in
``message_start_time`` order and their messages merged with a small heap, so memory holds only
the chunks whose time ranges overlap. A file without a readable footer/summary (truncated, e.g.
the recorder died) is scanned linearly (``mcap_scan``): every complete record is used, the last
partial chunk is decompressed as far as it goes, and the loss is counted (compare ``mcap recover``).
"""

from __future__ import annotations

import heapq
import struct
import zlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from logproc.errors import RecordingError
from logproc.io.base import ChannelInfo, RawMessage, ReadReport
from logproc.io.mcap_format import (
    CHUNK_HEAD,
    MAGIC,
    MSG_HEAD,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_SCHEMA,
    REC_HEAD,
    ChunkRef,
    Records,
    decompress,
    parsed_messages,
    read_str,
    read_str_map,
)
from logproc.io.mcap_scan import McapFile


class McapSource(McapFile):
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
        self._chunks: list[ChunkRef] = []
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
        opcode, length = REC_HEAD.unpack(raw)
        if opcode != OP_HEADER:
            return
        buf = memoryview(self._read_at(17, min(length, 1 << 16)))
        try:
            self.profile, off = read_str(buf, 0)
            self.library, _ = read_str(buf, off)
        except struct.error:
            pass

    def _read_summary(self) -> bool:
        """Use the footer and summary section; False when there are none (truncated file)."""
        footer_len = 1 + 8 + 8 + 8 + 4
        if self._size < 8 + footer_len + 8:
            return False
        footer_at = self._size - footer_len - 8
        tail = self._read_at(footer_at, footer_len + 8)
        if tail[-8:] != MAGIC or tail[0] != OP_FOOTER:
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
            opcode, length = REC_HEAD.unpack_from(buf, off)
            body = buf[off + 9 : off + 9 + length]
            off += 9 + length
            if opcode == OP_SCHEMA:
                self._add_schema(body)
            elif opcode == OP_CHANNEL:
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

    def _parse_chunk_index(self, body: memoryview) -> ChunkRef:
        start, end, chunk_offset, chunk_length = struct.unpack_from("<QQQQ", body, 0)
        (map_len,) = struct.unpack_from("<I", body, 32)
        off = 36
        offsets: dict[int, int] = {}
        for _ in range(map_len // 10):
            cid, moff = struct.unpack_from("<HQ", body, off)
            offsets[cid] = moff
            off += 10
        (mi_len,) = struct.unpack_from("<Q", body, off)
        return ChunkRef(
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
                opcode, length = REC_HEAD.unpack(raw)
                if opcode != OP_METADATA:
                    continue
                body = memoryview(self._read_at(moff + 9, length))
                try:
                    name, off = read_str(body, 0)
                    data, _ = read_str_map(body, off)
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

    def _chunk_plain(self, chunk: ChunkRef) -> tuple[bytes | memoryview, bool]:
        """The chunk's uncompressed records and whether the chunk is cut off; raises on
        a chunk that is not one, cannot be decompressed or fails its CRC."""
        raw = self._read_at(chunk.offset, chunk.length)
        partial = len(raw) < chunk.length
        if len(raw) < 9 + CHUNK_HEAD.size + 4 or raw[0] != OP_CHUNK:
            raise ValueError("no chunk record at its indexed offset")
        (length,) = struct.unpack_from("<Q", raw, 1)
        if 9 + length != chunk.length:
            raise ValueError("chunk length differs from its index")
        body = memoryview(raw)[9:]
        _start, _end, usize, crc = CHUNK_HEAD.unpack_from(body, 0)
        compression, off = read_str(body, CHUNK_HEAD.size)
        (rec_len,) = struct.unpack_from("<Q", body, off)
        if not partial and off + 8 + rec_len > len(body):
            raise ValueError("chunk records run past the chunk")
        plain = decompress(compression, body[off + 8 : off + 8 + rec_len], usize, partial=partial)
        if not partial and len(plain) != usize:
            raise ValueError(f"chunk decompresses to {len(plain)} bytes, not {usize}")
        if self.validate_crcs and not partial and crc and zlib.crc32(plain) != crc:
            self.report.crc_errors += 1
            raise ValueError("chunk CRC mismatch")
        return plain, partial

    def _chunk_messages(
        self, chunk: ChunkRef, channel_ids: set[int] | None, lo: int, hi: int
    ) -> list[RawMessage]:
        try:
            plain, partial = self._chunk_plain(chunk)
        except Exception as err:  # any damage inside a chunk is that chunk's loss, counted
            if not self.report.truncated:
                self._count_corrupt_chunk(chunk, err)
            return []
        out: list[RawMessage] = []
        channels = self._channels
        records = Records(memoryview(plain))
        try:
            for opcode, rec in records:
                if opcode == OP_MESSAGE:
                    cid, seq, log_time, pub = MSG_HEAD.unpack_from(rec, 0)
                    if channel_ids is not None and cid not in channel_ids:
                        continue
                    if log_time < lo or log_time >= hi:
                        continue
                    channel = channels.get(cid)
                    if channel is None:
                        self.report.corrupt_messages += 1
                        continue
                    out.append(RawMessage(channel, bytes(rec[MSG_HEAD.size :]), log_time, pub, seq))
                elif opcode == OP_SCHEMA:
                    self._add_schema(rec)
                elif opcode == OP_CHANNEL:
                    self._add_channel(rec)
        except (struct.error, ValueError, UnicodeDecodeError) as err:
            records.damaged = f"damaged record ({err})"
        if records.damaged and not partial and not self.report.truncated:
            self._count_corrupt_chunk(chunk, ValueError(records.damaged), parsed_messages(plain))
        return out

    def _count_corrupt_chunk(
        self, chunk: ChunkRef, err: Exception, have: set[tuple[int, int]] | None = None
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
            if len(head) < 15 or head[0] != OP_MESSAGE_INDEX:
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
            opcode, length = REC_HEAD.unpack(self._read_at(off, 9))
            if opcode in (OP_DATA_END, OP_FOOTER) or opcode == 0 or 0x10 < opcode < 0x80:
                return
            if off + 9 + length > self._size:
                return
            if opcode == OP_MESSAGE:
                rec = self._read_at(off + 9, length)
                if len(rec) < MSG_HEAD.size:
                    return  # the scan at open counted this damage
                cid, seq, log_time, pub = MSG_HEAD.unpack_from(rec, 0)
                ok = channel_ids is None or cid in channel_ids
                ok = ok and (start_ns is None or log_time >= start_ns)
                ok = ok and (end_ns is None or log_time < end_ns)
                if ok and cid in self._channels:
                    yield RawMessage(self._channels[cid], rec[MSG_HEAD.size :], log_time, pub, seq)
            elif opcode == OP_CHUNK:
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


__all__ = ["McapSource"]
