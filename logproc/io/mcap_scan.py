"""The linear scan of an MCAP file without a usable summary (truncated, damaged or unindexed):
every complete record is used, the last partial chunk decompressed as far as it goes, the loss
counted. ``McapFile`` also holds the byte access and schema/channel records that the indexed
reader (:class:`~logproc.io.mcap_source.McapSource`, which sets this state) shares."""

from __future__ import annotations

import struct
import zlib
from typing import IO

from logproc.io._ros import normalize_msgtype
from logproc.io.base import ChannelInfo, ReadReport
from logproc.io.mcap_format import (
    CHUNK_HEAD,
    MAGIC,
    MSG_HEAD,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    REC_HEAD,
    SUMMARY_OPS,
    ChunkRef,
    Records,
    decompress,
    read_bytes,
    read_str,
    read_str_map,
)


class McapFile:
    """An open MCAP file: byte access, its schema and channel records, and the linear scan."""

    validate_crcs: bool
    report: ReadReport
    _file: IO[bytes]
    _size: int
    _schemas: dict[int, tuple[str, str, bytes]]
    _channels: dict[int, ChannelInfo]
    _chunks: list[ChunkRef]
    _counts: dict[int, int] | None
    _stats: dict[int, tuple[int, int | None, int | None]] | None
    _metadata_offsets: list[int]
    _top_level_messages: bool
    _scanned: bool
    _scan_end: int

    def _read_at(self, offset: int, n: int) -> bytes:
        n = min(n, self._size - offset)  # a damaged length must not allocate past the file
        if n <= 0 or offset < 0:
            return b""
        self._file.seek(offset)
        return self._file.read(n)

    def _add_schema(self, body: memoryview) -> None:
        (sid,) = struct.unpack_from("<H", body, 0)
        name, off = read_str(body, 2)
        encoding, off = read_str(body, off)
        data, _ = read_bytes(body, off)
        self._schemas[sid] = (name, encoding, data)

    def _add_channel(self, body: memoryview) -> None:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, off = read_str(body, 4)
        encoding, off = read_str(body, off)
        meta, _ = read_str_map(body, off)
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
            opcode, length = REC_HEAD.unpack(raw)
            body_off = off + 9
            if opcode in (OP_DATA_END, OP_FOOTER) or opcode == 0x08 or opcode == 0x0B:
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
            if opcode == OP_CHUNK:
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
                if opcode == OP_MESSAGE:
                    lost = 1
                break
            else:
                rec = memoryview(self._read_at(body_off, length))
                try:
                    if opcode == OP_SCHEMA:
                        self._add_schema(rec)
                    elif opcode == OP_CHANNEL:
                        self._add_channel(rec)
                    elif opcode == OP_MESSAGE:
                        cid, _seq, log_time, _pub = MSG_HEAD.unpack_from(rec, 0)
                        self._top_level_messages = True
                        counts[cid] = counts.get(cid, 0) + 1
                        firsts[cid] = min(firsts.get(cid, log_time), log_time)
                        lasts[cid] = max(lasts.get(cid, log_time), log_time)
                        recovered += 1
                        msg_bytes += length
                    elif opcode == OP_METADATA:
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
            opcode, length = REC_HEAD.unpack(self._read_at(pos, 9))
            end = pos + 9 + length
            if opcode == OP_FOOTER:
                return bool(length == 20 and end + 8 == self._size)
            if first and opcode == OP_DATA_END:
                if length != 4:
                    return False
            elif opcode not in SUMMARY_OPS:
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
        head = self._read_at(off, 9 + CHUNK_HEAD.size + 4 + 4 + 8)
        if len(head) < 9 + CHUNK_HEAD.size + 4:
            return False
        _op, length = REC_HEAD.unpack_from(head, 0)
        start, end, _usize, _crc = CHUNK_HEAD.unpack_from(head, 9)
        (n,) = struct.unpack_from("<I", head, 9 + CHUNK_HEAD.size)
        name_at = 9 + CHUNK_HEAD.size + 4
        if n not in (0, 3, 4) or off + 9 + length > self._size or start > end:
            return False
        if bytes(head[name_at : name_at + n]) not in (b"", b"lz4", b"zstd") or len(head) < name_at + n + 8:
            return False
        (records,) = struct.unpack_from("<Q", head, name_at + n)
        return bool(records == length - (CHUNK_HEAD.size + 4 + n + 8))

    def _scan_chunk(
        self, offset: int, body: memoryview, length: int, partial: bool
    ) -> tuple[ChunkRef | None, list[tuple[int, int, int]], int]:
        """(chunk ref, [(channel id, log_time, size)], uncompressed bytes lost)."""
        if len(body) < CHUNK_HEAD.size + 4:
            return None, [], 0
        start, end, usize, crc = CHUNK_HEAD.unpack_from(body, 0)
        try:
            compression, off = read_str(body, CHUNK_HEAD.size)
            if off + 8 > len(body):
                return None, [], usize
            (rec_len,) = struct.unpack_from("<Q", body, off)
            data = bytes(body[off + 8 : off + 8 + rec_len])
            plain = decompress(compression, data, usize, partial=partial)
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
        recs = Records(memoryview(plain))
        try:
            for opcode, rec in recs:
                if opcode == OP_MESSAGE:
                    cid, _seq, log_time, _pub = MSG_HEAD.unpack_from(rec, 0)
                    records.append((cid, log_time, len(rec)))
                    cids.add(cid)
                elif opcode == OP_SCHEMA:
                    self._add_schema(rec)
                elif opcode == OP_CHANNEL:
                    self._add_channel(rec)
        except (struct.error, ValueError, UnicodeDecodeError) as err:
            recs.damaged = str(err)
        if recs.damaged and not partial:
            self.report.corrupt_chunks += 1
            self.report.lost_messages += 1
            self.report.notes.append(f"chunk at byte {offset}: {recs.damaged}; the rest skipped")
        parsed = sum(9 + r[2] for r in records)
        lost_bytes = max(0, usize - parsed) if partial else 0
        ref = ChunkRef(
            start_ns=start,
            end_ns=end,
            offset=offset,
            length=9 + length,
            channel_ids=frozenset(cids),
            message_index_offsets={},
            message_index_length=0,
        )
        return ref, records, lost_bytes


__all__ = ["McapFile"]
