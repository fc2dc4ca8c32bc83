"""ROS 1 ``.bag`` and ROS 2 bag folders (``.db3`` or ``.mcap`` + ``metadata.yaml``) via rosbags."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from logproc.errors import RecordingError
from logproc.io import _ros
from logproc.io.base import ChannelInfo, RawMessage, ReadReport


class BagSource:
    """A :class:`~logproc.io.base.Source` over ``rosbags.highlevel.AnyReader``.

    The bag's own message definitions are used; a ROS 2 bag without them falls back to the
    humble typestore. A bag's single timestamp is both ``log_time`` and ``publish_time``.
    """

    def __init__(self, path: Path, kind: str) -> None:
        from rosbags.highlevel import AnyReader, AnyReaderError

        self.path = path
        self.kind = kind  # "bag1" | "bag2"
        self.report = ReadReport()
        version = 1 if kind == "bag1" else 2
        try:
            self._reader = AnyReader([path], default_typestore=_ros.typestore(version))
            self._reader.open()
        except (AnyReaderError, OSError, ValueError, KeyError) as err:
            hint = None
            text = str(err)
            if "index" in text.lower():
                hint = "the bag is not indexed (truncated?): run `rosbag reindex` on a copy"
            raise RecordingError(
                f"cannot open {kind} recording: {text}", path=path, hint=hint
            ) from err
        except Exception as err:  # sqlite3.DatabaseError, yaml errors, ...
            raise RecordingError(f"cannot open {kind} recording: {err}", path=path) from err
        self._conns = list(self._reader.connections)
        self._channels: list[ChannelInfo] = []
        self._by_conn: dict[int, ChannelInfo] = {}
        store = self._reader.typestore
        for i, conn in enumerate(self._conns):
            msgdef = conn.msgdef.data if conn.msgdef is not None else ""
            if version == 1:
                pkg, _, name = conn.msgtype.partition("/msg/")
                schema_name = f"{pkg}/{name}" if name else conn.msgtype
                encoding, schema_encoding = "ros1", "ros1msg"
            else:
                schema_name = conn.msgtype
                encoding = getattr(conn.ext, "serialization_format", "cdr") or "cdr"
                schema_encoding = (
                    "ros2idl" if msgdef.startswith("=" * 80 + "\nIDL: ") else "ros2msg"
                )
                if not msgdef:
                    try:
                        msgdef = store.generate_msgdef(conn.msgtype, ros_version=2)[0]
                    except Exception:
                        msgdef = ""
            channel = ChannelInfo(
                id=i,
                topic=conn.topic,
                msgtype=conn.msgtype,
                message_encoding=encoding,
                schema_name=schema_name,
                schema_encoding=schema_encoding,
                schema_data=msgdef.encode(),
            )
            self._channels.append(channel)
            self._by_conn[id(conn)] = channel
        self._stats: dict[int, tuple[int, int | None, int | None]] | None = None
        if kind == "bag1":
            self._check_bag1_index()

    def _check_bag1_index(self) -> None:
        """Messages the chunk infos declare that the index does not hand out (an undefined
        connection id, or fewer index entries than declared) are counted as lost."""
        inner = self._reader.readers[0]
        infos = getattr(inner, "chunk_infos", None) or []
        indexes = getattr(inner, "indexes", None) or {}
        known = {c.id for c in getattr(inner, "connections", [])}
        declared: dict[int, int] = {}
        for info in infos:
            for cid, n in getattr(info, "connection_counts", {}).items():
                declared[cid] = declared.get(cid, 0) + int(n)
        for cid, n in sorted(declared.items()):
            have = len(indexes.get(cid, ())) if cid in known else 0
            if n > have:
                self.report.lost_messages += n - have
                what = "an undefined connection" if cid not in known else "connection"
                self.report.notes.append(
                    f"{n - have} message(s) of {what} {cid} declared by the chunk index are unreadable"
                )

    def channels(self) -> Sequence[ChannelInfo]:
        return list(self._channels)

    def message_count(self) -> int:
        return int(sum(c.msgcount for c in self._conns))

    def expected_count(self, channel_ids: set[int]) -> int | None:
        return int(sum(c.msgcount for c, ch in zip(self._conns, self._channels, strict=True) if ch.id in channel_ids))

    def _guarded(self, messages: Iterator[tuple[Any, int, bytes]]) -> Iterator[tuple[Any, int, bytes]]:
        """The reader's messages until it fails on damaged data: the failure is counted (what
        was not read shows as missing against the index) instead of ending the run."""
        try:
            yield from messages
        except Exception as err:  # rosbags raises many kinds on damaged data
            note = f"reading stopped at damaged data ({type(err).__name__}: {err})"
            if note not in self.report.notes:  # the same damage met by another pass
                self.report.read_errors += 1
                self.report.notes.append(note)

    def topic_stats(self) -> dict[int, tuple[int, int | None, int | None]]:
        if self._stats is not None:
            return self._stats
        stats: dict[int, tuple[int, int | None, int | None]] = {}
        inner = self._reader.readers[0]
        indexes = getattr(inner, "indexes", None)
        if self.kind == "bag1" and isinstance(indexes, dict):
            # ROS 1 bags keep a per-connection time index in memory: no data read needed.
            for conn, channel in zip(self._conns, self._channels, strict=True):
                entries = indexes.get(conn.id, [])
                stats[channel.id] = (
                    len(entries),
                    int(entries[0].time) if entries else None,
                    int(entries[-1].time) if entries else None,
                )
        else:
            firsts: dict[int, int] = {}
            lasts: dict[int, int] = {}
            counts: dict[int, int] = {}
            for conn, timestamp, _raw in self._guarded(self._reader.messages()):
                cid = self._by_conn[id(conn)].id
                counts[cid] = counts.get(cid, 0) + 1
                firsts.setdefault(cid, timestamp)
                lasts[cid] = timestamp
            for channel in self._channels:
                n = counts.get(channel.id, 0)
                stats[channel.id] = (n, firsts.get(channel.id), lasts.get(channel.id))
        self._stats = stats
        return stats

    def messages(
        self,
        channel_ids: set[int] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RawMessage]:
        conns = (
            [c for c, ch in zip(self._conns, self._channels, strict=True) if ch.id in channel_ids]
            if channel_ids is not None
            else []
        )
        if channel_ids is not None and not conns:
            return
        messages = self._reader.messages(connections=conns, start=start_ns, stop=end_ns)
        for conn, timestamp, raw in self._guarded(messages):
            channel = self._by_conn.get(id(conn))
            if channel is None:
                self.report.corrupt_messages += 1
                continue
            yield RawMessage(channel, bytes(raw), timestamp, timestamp, 0)

    def decoder(self, channel: ChannelInfo) -> Callable[[bytes], Any]:
        store = self._reader.typestore
        typename = channel.msgtype
        if channel.message_encoding == "ros1":
            return lambda data: store.deserialize_ros1(data, typename)
        return lambda data: store.deserialize_cdr(data, typename)

    def typestore_for(self, channel: ChannelInfo) -> Any:
        """The typestore that decodes the channel (the bag's own definitions)."""
        return self._reader.typestore

    def metadata(self) -> dict[str, dict[str, str]]:
        """ROS 2 bags: ``custom_data`` keys ``name.key`` (as RecordingWriter writes them)."""
        out: dict[str, dict[str, str]] = {}
        inner = self._reader.readers[0]
        meta = getattr(getattr(inner, "storage", inner), "metadata", None)
        custom = getattr(meta, "custom", None) or {}
        for key, value in custom.items():
            name, _, sub = str(key).partition(".")
            out.setdefault(name if sub else "custom_data", {})[sub or name] = str(value)
        return out

    def close(self) -> None:
        self._reader.close()
