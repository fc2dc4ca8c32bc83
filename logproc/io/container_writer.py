"""The container side of writing a recording: the temp output renamed into place, the MCAP
sink and the rosbags writers, serialized / protobuf / copied-through messages, metadata."""

from __future__ import annotations

import os
import secrets
import shutil
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, get_args

from logproc import __version__, files
from logproc.errors import WriterError
from logproc.io import _ros

RecordingFormat = Literal["mcap-ros2", "mcap-protobuf", "bag1", "bag2"]
RECORDING_FORMATS: tuple[str, ...] = get_args(RecordingFormat)
Compression = Literal["zstd", "lz4", "none"]


def temp_sibling(path: Path) -> Path:
    """A fresh temp name next to ``path`` (same file system, so the final rename is atomic)."""
    return path.with_name(f"{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")


def replace_path(src: Path, dst: Path) -> None:
    """Move ``src`` (file or folder) onto ``dst``, replacing what is there."""
    if dst.is_dir() and not dst.is_symlink():
        old = temp_sibling(dst)
        os.replace(dst, old)
        os.replace(src, dst)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(src, dst)


def _replaceable(path: Path, fmt: str) -> Path:
    """Where the finished output goes (a symlink's target); refuses what must not be replaced:
    devices, pipes, a folder (unless it is an empty folder or a ROS 2 bag, for ``bag2``)."""
    target = files.output_target(path)
    if not target.exists() or target.is_file():
        return target
    if target.is_dir():
        if fmt == "bag2" and (not any(target.iterdir()) or (target / "metadata.yaml").is_file()):
            return target
        raise WriterError("the output is a folder", path=path, hint="give a file path that is not a folder")
    raise WriterError(
        "the output is not a regular file (a device or a pipe cannot hold a recording)", path=path
    )


class _McapSink:
    """The mcap writer with schema/channel bookkeeping; any message encoding."""

    def __init__(self, path: Path, profile: str, compression: Compression, chunk_size: int) -> None:
        from mcap.writer import CompressionType, Writer

        self._file = path.open("wb")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression]
        self.writer = Writer(self._file, compression=comp, chunk_size=chunk_size)
        self.writer.start(profile=profile, library=f"logproc {__version__}")
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[tuple[str, int, str], int] = {}

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        if key not in self._schemas:
            self._schemas[key] = self.writer.register_schema(name, encoding, data)
        return self._schemas[key]

    def channel(
        self,
        topic: str,
        schema_id: int,
        message_encoding: str,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        key = (topic, schema_id, message_encoding)
        if key not in self._channels:
            self._channels[key] = self.writer.register_channel(
                topic, message_encoding, schema_id, dict(metadata or {})
            )
        return self._channels[key]

    def message(
        self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int, sequence: int
    ) -> None:
        self.writer.add_message(channel_id, log_time_ns, data, publish_time_ns, sequence=sequence)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        self.writer.add_metadata(name, dict(data))

    def finish(self) -> None:
        self.writer.finish()  # type: ignore[no-untyped-call]
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class ContainerWriter:
    """One output container: :class:`~logproc.io.writer.RecordingWriter` (which documents the
    constructor's arguments) adds the typed messages on top."""

    def __init__(
        self,
        path: str | Path,
        fmt: RecordingFormat,
        *,
        profile_metadata: dict[str, str] | None = None,
        compression: Compression = "zstd",
        chunk_size: int = 1 << 20,
        overwrite: bool = True,
        profile: str | None = None,
    ) -> None:
        if fmt not in RECORDING_FORMATS:
            raise WriterError(
                f"unknown recording format {fmt!r}",
                path=path,
                hint=f"use one of {', '.join(RECORDING_FORMATS)}",
            )
        self.path = Path(path)
        self.fmt: RecordingFormat = fmt
        if self.path.exists() and not overwrite:
            raise WriterError("output exists already", path=self.path, hint="pass overwrite=True")
        self._target = _replaceable(self.path, fmt)
        if not self.path.parent.is_dir():
            raise WriterError(
                "output folder does not exist", path=self.path, hint="create the folder first"
            )
        self.ros_version = 1 if fmt == "bag1" else 2
        #: the MCAP header's profile ("" for bags)
        self.profile = ""
        self._closed = False
        self._sequence: dict[str, int] = {}
        self._rosbag: Any = None
        self._connections: dict[tuple[str, str], Any] = {}
        self._bag_metadata: dict[str, dict[str, str]] = {}
        self._custom_types: dict[str, str] = {}
        self._msgdefs: dict[str, bytes] = {}
        self._store = _ros.typestore(self.ros_version)
        self._mcap: _McapSink | None = None
        try:
            if fmt in ("mcap-ros2", "mcap-protobuf"):
                self._tmp = temp_sibling(self._target)
                if profile is None:
                    profile = "ros2" if fmt == "mcap-ros2" else ""
                self.profile = profile
                self._mcap = _McapSink(self._tmp, profile, compression, chunk_size)
            elif fmt == "bag1":
                from rosbags.rosbag1 import Writer as Bag1Writer

                self._tmp = temp_sibling(self._target)
                self._rosbag = Bag1Writer(self._tmp)
                if compression == "lz4":
                    self._rosbag.set_compression(Bag1Writer.CompressionFormat.LZ4)
                self._rosbag.open()
            else:
                from rosbags.rosbag2 import Writer as Bag2Writer

                # The .db3 inside is named after its folder: build it under its final name in a
                # temp parent, then move the folder.
                self._tmp = temp_sibling(self._target)
                self._tmp.mkdir()
                self._rosbag = Bag2Writer(self._tmp / self._target.name, version=8)
                self._rosbag.open()
        except OSError as err:
            raise WriterError(f"cannot create output: {err}", path=self.path) from err
        meta = {"logproc_version": __version__, "format": fmt, **(profile_metadata or {})}
        self.write_metadata("logproc", meta)

    def close(self) -> None:
        """Finish the container and rename it into place."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._mcap is not None:
                self._mcap.finish()
                replace_path(self._tmp, self._target)
            elif self.fmt == "bag1":
                self._rosbag.close()
                replace_path(self._tmp, self._target)
            else:
                for name, data in self._bag_metadata.items():
                    for key, value in data.items():
                        self._rosbag.set_custom_data(f"{name}.{key}", value)
                self._rosbag.close()
                replace_path(self._tmp / self._target.name, self._target)
                shutil.rmtree(self._tmp, ignore_errors=True)
        except Exception as err:
            self._remove_tmp()
            raise WriterError(f"cannot finish output: {err}", path=self.path) from err

    def abort(self) -> None:
        """Drop the temp output; the target path is untouched."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._mcap is not None:
                self._mcap.abort()
            elif self._rosbag is not None:
                self._rosbag.abort()
        finally:
            self._remove_tmp()

    def _remove_tmp(self) -> None:
        if self._tmp.is_dir():
            shutil.rmtree(self._tmp, ignore_errors=True)
        else:
            self._tmp.unlink(missing_ok=True)

    # -- low level ------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise WriterError("writer is closed", path=self.path)

    def register_msgdef(self, msgtype: str, msgdef: str) -> None:
        """Register a custom ROS message type (``pkg/msg/Name``) from its ``.msg`` text."""
        from rosbags.typesys import get_types_from_msg

        if self.ros_version == 2 and self._store is _ros.typestore(2):
            self._store = _ros.fresh_typestore(2)
        elif self.ros_version == 1 and self._store is _ros.typestore(1):
            self._store = _ros.fresh_typestore(1)
        self._store.register(get_types_from_msg(msgdef, msgtype))
        self._custom_types[msgtype] = msgdef
        self._msgdefs.pop(msgtype, None)

    @property
    def types(self) -> Any:
        """The typestore's message classes, keyed ``pkg/msg/Name``."""
        return self._store.types

    def write_ros(
        self,
        topic: str,
        msgtype: str,
        message: object,
        log_time_ns: int,
        *,
        publish_time_ns: int | None = None,
        latching: bool = False,
    ) -> None:
        """Serialize a typestore message (ROS 1 or ROS 2 per format) and write it."""
        self._check_open()
        store = self._store
        if self.ros_version == 1:
            data = bytes(store.serialize_ros1(message, msgtype))
        else:
            data = bytes(store.serialize_cdr(message, msgtype))
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        if self._mcap is not None:
            msgdef = self._msgdefs.get(msgtype)
            if msgdef is None:
                msgdef = store.generate_msgdef(msgtype, ros_version=2)[0].encode()
                self._msgdefs[msgtype] = msgdef
            schema_id = self._mcap.schema(msgtype, "ros2msg", msgdef)
            channel_id = self._mcap.channel(topic, schema_id, "cdr")
            self._mcap.message(channel_id, data, log_time_ns, publish, self._next_sequence(topic))
            return
        key = (topic, msgtype)
        conn = self._connections.get(key)
        if conn is None:
            if self.ros_version == 1:
                conn = self._rosbag.add_connection(
                    topic, msgtype, typestore=store, latching=1 if latching else None
                )
            else:
                conn = self._rosbag.add_connection(topic, msgtype, typestore=store)
            self._connections[key] = conn
        self._rosbag.write(conn, log_time_ns, data)

    def write_protobuf(
        self, topic: str, message: Any, log_time_ns: int, *, publish_time_ns: int | None = None
    ) -> None:
        """Write a protobuf message (e.g. a Foxglove schema) into an MCAP."""
        self._check_open()
        if self._mcap is None:
            raise WriterError(
                f"protobuf messages need an MCAP output, not {self.fmt}", path=self.path
            )
        self._check_encoding(topic, "protobuf")
        from mcap_protobuf.schema import build_file_descriptor_set

        cls = type(message)
        name = cls.DESCRIPTOR.full_name
        fds = self._msgdefs.get(name)
        if fds is None:
            fds = build_file_descriptor_set(cls).SerializeToString()
            self._msgdefs[name] = fds
        schema_id = self._mcap.schema(name, "protobuf", fds)
        channel_id = self._mcap.channel(topic, schema_id, "protobuf")
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        self._mcap.message(
            channel_id,
            message.SerializeToString(),
            log_time_ns,
            publish,
            self._next_sequence(topic),
        )

    def write_raw(
        self,
        topic: str,
        *,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int = 0,
        channel_metadata: Mapping[str, str] | None = None,
    ) -> None:
        """Copy an already serialized message through unchanged (MCAP outputs only)."""
        self._check_open()
        if self._mcap is None:
            raise WriterError(f"copy-through needs an MCAP output, not {self.fmt}", path=self.path)
        self._check_encoding(topic, message_encoding)
        schema_id = (
            self._mcap.schema(schema_name, schema_encoding, schema_data) if schema_name else 0
        )
        channel_id = self._mcap.channel(topic, schema_id, message_encoding, channel_metadata)
        self._mcap.message(channel_id, data, log_time_ns, publish_time_ns, sequence)

    def _check_encoding(self, topic: str, message_encoding: str) -> None:
        if self.profile == "ros2" and message_encoding != "cdr":
            raise WriterError(
                f"{topic}: a {message_encoding!r} channel cannot go into a ros2-profile MCAP",
                path=self.path,
                hint="open the writer with profile=mcap_profile(<the channels' encodings>)",
            )

    def _next_sequence(self, topic: str) -> int:
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        return seq

    def _header(self, stamp_ns: int, frame_id: str, topic: str) -> Any:
        return _ros.ros_header(self.ros_version, stamp_ns, frame_id, self._sequence.get(topic, 0))

    def write_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (MCAP); ROS 2 bags keep it as ``custom_data`` ``name.key``.

        ROS 1 bags have no metadata record: it is dropped there (with a warning).
        """
        self._check_open()
        clean = {str(k): str(v) for k, v in data.items()}
        if self._mcap is not None:
            self._mcap.metadata(name, clean)
        elif self.fmt == "bag2":
            self._bag_metadata.setdefault(name, {}).update(clean)
        elif name != "logproc":
            warnings.warn(
                f"{self.path}: ROS 1 bags have no metadata records; {name!r} not written",
                stacklevel=2,
            )
