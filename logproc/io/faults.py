"""Fault injection for the readers: small valid recordings, mutated, read back and judged.

Used by the fuzz test (``tests/io/test_faults.py``) and ``benchmarks/faults.py``. A *seed* is
a small valid recording written with :class:`~logproc.io.writer.RecordingWriter` (MCAP ROS 2
with zstd / lz4 / no compression, MCAP Foxglove protobuf, ROS 1 bag, ROS 2 db3 bag). A *case*
mutates one seed (truncation, bit flips, byte edits, record field edits, SQLite row edits) or
rewrites it with bad content (corrupt, empty, duplicate or zero-stamped frames), reads it
with :func:`~logproc.io.open_recording` in a worker process (killed past a timeout) and is
judged:

- ``ok``: every frame, IMU sample and pose read back, nothing reported;
- ``error``: a :class:`~logproc.errors.LogprocError` (a clear, one-line error);
- ``loss``: fewer items, or reported problems, with the loss counted in the read report;
- ``traceback``: any other exception; ``hang``: past the timeout;
- ``silent_loss``: fewer items than the seed and nothing counted;
- ``input_changed`` / ``wrote_outside``: the input or its folder differ after the read.

The last four must never happen.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import random
import shutil
import sqlite3
import struct
import tempfile
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import numpy as np

SEEDS: dict[str, tuple[str, dict[str, Any]]] = {
    "mcap-ros2-zstd": ("mcap-ros2", {"compression": "zstd", "chunk_size": 12_000}),
    "mcap-ros2-lz4": ("mcap-ros2", {"compression": "lz4", "chunk_size": 12_000}),
    "mcap-ros2-none": ("mcap-ros2", {"compression": "none", "chunk_size": 12_000}),
    "mcap-protobuf": ("mcap-protobuf", {"compression": "zstd", "chunk_size": 12_000}),
    "bag1": ("bag1", {}),
    "bag2": ("bag2", {}),
}
OPERATORS = ("truncate", "bitflip", "bitflips", "byte", "zero_block", "insert", "field", "content")
BAD_KINDS = ("traceback", "hang", "silent_loss", "input_changed", "wrote_outside")
T0 = 1_700_000_000_000_000_000
DT = 100_000_000


@dataclass(frozen=True)
class Counts:
    """What one read gave: items read, and whether the report counted any loss."""

    frames: int
    imu: int
    poses: int
    counted: bool
    dropped: int


@dataclass
class Outcome:
    seed: str
    operator: str
    label: str
    kind: str
    detail: str = ""
    frames: int = 0


@dataclass
class Seed:
    name: str
    path: Path  # the file to mutate (a bag2's .db3)
    root: Path  # what is opened (a bag2's folder)
    counts: Counts


# -- seeds ----------------------------------------------------------------------------------


def _image(i: int) -> np.ndarray[Any, np.dtype[np.uint8]]:
    y, x = np.mgrid[0:48, 0:64].astype(np.float64)
    r = 128 + 100 * np.sin(x / 9.0 + i)
    g = 128 + 100 * np.cos(y / 7.0 - i)
    b = 128 + 60 * np.sin((x + y) / 11.0)
    return np.asarray(np.clip(np.stack([r, g, b], axis=2), 0, 255), dtype=np.uint8)


def write_seed(
    path: Path,
    fmt: str,
    *,
    n: int = 6,
    faults: dict[int, str] | None = None,
    **writer: Any,
) -> None:
    """A recording of ``n`` PNG frames with camera info, IMU (2 per frame) and poses.

    ``faults``: frame index -> ``corrupt`` (a damaged PNG), ``empty`` (no payload), ``dup``
    (the previous frame's stamp), ``zero`` (stamp 0), ``huge`` (a PNG header of 20000x20000)."""
    from logproc.geometry import Camera, Pose, exp_so3
    from logproc.io.images import encode_compressed
    from logproc.io.writer import RecordingWriter
    from logproc.records import ImuSample, PoseSample

    cam = Camera(64, 48, 50.0, 51.0, 31.5, 23.5, "plumb_bob", (0.1, -0.01, 0.001, 0.002, 0.0))
    faults = faults or {}
    previous = T0
    with RecordingWriter(path, fmt, **writer) as w:  # type: ignore[arg-type]
        for i in range(n):
            t = T0 + i * DT
            stamp = {"dup": previous, "zero": 0}.get(faults.get(i, ""), t)
            data = encode_compressed(_image(i), "png")
            kind = faults.get(i)
            if kind == "corrupt":
                data = data[:40] + bytes(len(data) - 40)
            elif kind == "empty":
                data = b""
            elif kind == "huge":
                data = _huge_png_header()
            w.write_camera_info("/cam/camera_info", t, t, cam, "camera")
            w.write_compressed_image("/cam/image", stamp, t, data, "png", "camera")
            for k in range(2):
                ti = t + k * DT // 2
                w.write_imu(
                    "/imu",
                    ImuSample(ti, ti, "imu", np.array([0.01 * k, 0.0, 0.0]), np.array([0.0, 0.0, 9.81])),
                )
            pose = Pose(exp_so3(np.array([0.0, 0.05 * i, 0.01])), np.array([0.1 * i, 0.0, 1.0]))
            w.write_pose("/gt/pose", PoseSample(t, t, "map", "", pose))
            previous = stamp


def _huge_png_header() -> bytes:
    """A valid-looking PNG signature + IHDR claiming 20000x20000 (the pixel limit's case)."""
    import zlib

    ihdr = struct.pack(">IIBBBBB", 20000, 20000, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return (
        b"\x89PNG\r\n\x1a\n"
        + struct.pack(">I", len(ihdr))
        + chunk
        + struct.pack(">I", zlib.crc32(chunk))
        + b"\x00" * 64
    )


def make_seeds(folder: Path, names: Sequence[str] = tuple(SEEDS)) -> dict[str, Seed]:
    """Write each seed into ``folder`` and read it once for its counts."""
    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, Seed] = {}
    for name in names:
        fmt, writer = SEEDS[name]
        root = folder / (name if fmt == "bag2" else f"{name}.{'bag' if fmt == 'bag1' else 'mcap'}")
        write_seed(root, fmt, **writer)
        path = next(root.glob("*.db3")) if fmt == "bag2" else root
        counts = read_counts(root)
        if isinstance(counts, str) or counts.counted:
            raise RuntimeError(f"seed {name} does not read back cleanly: {counts}")
        out[name] = Seed(name, path, root, counts)
    return out


# -- reading ------------------------------------------------------------------------------


def read_counts(root: Path) -> Counts | str:
    """Everything a reader gives of the recording; a string is a LogprocError's one line."""
    from logproc.errors import LogprocError
    from logproc.io import open_recording

    try:
        with open_recording(root) as rec:
            rec.topics()
            rec.camera()
            frames = sum(1 for _ in rec.frames())
            imu = sum(1 for _ in rec.imu())
            poses = sum(1 for _ in rec.poses())
            report = rec.report()
            return Counts(frames, imu, poses, report.has_losses(), report.frames_dropped())
    except LogprocError as err:
        return err.one_line()


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def judge(seed: Counts, got: Counts | str) -> tuple[str, str]:
    """(kind, detail) of a read that did not raise anything but a LogprocError."""
    if isinstance(got, str):
        return "error", got
    fewer = got.frames < seed.frames or got.imu < seed.imu or got.poses < seed.poses
    if got.counted:
        return "loss", f"frames {got.frames}/{seed.frames}, dropped {got.dropped}"
    if fewer:
        return "silent_loss", (
            f"frames {got.frames}/{seed.frames}, imu {got.imu}/{seed.imu}, "
            f"poses {got.poses}/{seed.poses}, nothing counted"
        )
    return "ok", ""


# -- mutations ------------------------------------------------------------------------------


def _mcap_records(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of each top-level MCAP record of a valid file."""
    out = []
    off = 8
    while off + 9 <= len(data) - 8:
        _op, length = struct.unpack_from("<BQ", data, off)
        out.append((off, 9 + length))
        off += 9 + length
    return out


def _bag1_records(data: bytes) -> list[tuple[int, int]]:
    """(offset, header length) of each ROS 1 bag record (header fields are the edit targets)."""
    out = []
    off = data.find(b"\n") + 1
    while off > 0 and off + 8 <= len(data):
        (hlen,) = struct.unpack_from("<I", data, off)
        if off + 4 + hlen + 4 > len(data):
            break
        (dlen,) = struct.unpack_from("<I", data, off + 4 + hlen)
        out.append((off, 4 + hlen))
        off += 4 + hlen + 4 + dlen
    return out


def _field_edit(data: bytearray, rng: random.Random, kind: str) -> str:
    """Rewrite 1, 2, 4 or 8 bytes at a field position of a record with a chosen value."""
    records = _mcap_records(bytes(data)) if data[:5] == b"\x89MCAP" else _bag1_records(bytes(data))
    if not records:
        return "no records"
    off, length = rng.choice(records)
    width = rng.choice((1, 2, 4, 8))
    pos = off + rng.randrange(0, max(1, min(length, 64) - width))
    value = rng.choice((0, 1, (1 << (8 * width)) - 1, rng.getrandbits(8 * width)))
    if kind == "bag1" and rng.random() < 0.5:
        value = int.from_bytes(data[pos : pos + width], "little") + rng.choice((-1, 1))
        value %= 1 << (8 * width)
    data[pos : pos + width] = value.to_bytes(width, "little")
    return f"field {width}B@{pos}={value}"


def _sqlite_edit(path: Path, rng: random.Random) -> str:
    """A row edit in a ROS 2 .db3: a message deleted, its stamp, topic or data changed."""
    con = sqlite3.connect(path)
    try:
        ids = [r[0] for r in con.execute("SELECT id FROM messages")]
        row = rng.choice(ids)
        what = rng.choice(("delete", "timestamp", "topic", "truncate", "zero_data"))
        if what == "delete":
            con.execute("DELETE FROM messages WHERE id = ?", (row,))
        elif what == "timestamp":
            con.execute("UPDATE messages SET timestamp = ? WHERE id = ?", (rng.choice((0, T0, -1, 1 << 62)), row))
        elif what == "topic":
            con.execute("UPDATE messages SET topic_id = ? WHERE id = ?", (rng.randrange(0, 9), row))
        elif what == "truncate":
            con.execute("UPDATE messages SET data = substr(data, 1, ?) WHERE id = ?", (rng.randrange(0, 64), row))
        else:
            con.execute("UPDATE messages SET data = zeroblob(length(data)) WHERE id = ?", (row,))
        con.commit()
    finally:
        con.close()
    return f"sqlite {what} row {row}"


def mutate(seed: Seed, operator: str, rng: random.Random, case_dir: Path) -> tuple[Path, str]:
    """Copy the seed into ``case_dir`` with one mutation; (what to open, a label)."""
    fmt = SEEDS[seed.name][0]
    root = case_dir / seed.root.name
    if seed.root.is_dir():
        shutil.copytree(seed.root, root)
        target = root / seed.path.name
    else:
        shutil.copyfile(seed.root, root)
        target = root
    if operator == "content":
        faults = {i: rng.choice(("corrupt", "empty", "dup", "zero", "huge")) for i in rng.sample(range(6), rng.randint(1, 3))}
        if fmt == "bag2":
            shutil.rmtree(root)
        else:
            root.unlink()
        write_seed(root, fmt, faults=faults, **SEEDS[seed.name][1])
        return root, f"content {sorted(faults.items())}"
    if operator == "field" and fmt == "bag2":
        return root, _sqlite_edit(target, rng)
    data = bytearray(target.read_bytes())
    n = len(data)
    if operator == "truncate":
        cut = rng.randrange(0, n)
        del data[cut:]
        label = f"truncate@{cut}/{n}"
    elif operator == "bitflip":
        pos = rng.randrange(n)
        data[pos] ^= 1 << rng.randrange(8)
        label = f"bitflip@{pos}"
    elif operator == "bitflips":
        k = rng.randint(2, 16)
        for _ in range(k):
            data[rng.randrange(n)] ^= 1 << rng.randrange(8)
        label = f"{k} bitflips"
    elif operator == "byte":
        pos = rng.randrange(n)
        data[pos] = rng.choice((0, 0xFF, rng.randrange(256)))
        label = f"byte@{pos}={data[pos]}"
    elif operator == "zero_block":
        pos, k = rng.randrange(n), rng.randint(1, 64)
        data[pos : pos + k] = bytes(len(data[pos : pos + k]))
        label = f"zero {k}@{pos}"
    elif operator == "insert":
        pos, k = rng.randrange(n), rng.randint(1, 16)
        data[pos:pos] = bytes(rng.getrandbits(8) for _ in range(k))
        label = f"insert {k}@{pos}"
    elif operator == "field":
        label = _field_edit(data, rng, fmt)
    else:
        raise ValueError(f"unknown operator {operator!r}")
    target.write_bytes(bytes(data))
    return root, label


# -- running cases in workers with a timeout ------------------------------------------------


def run_case(seed: Seed, operator: str, case_seed: int, work: Path) -> Outcome:
    """Mutate, read (in this process), judge, and check the input and its folder after."""
    rng = random.Random(case_seed)
    case_dir = Path(tempfile.mkdtemp(dir=work))
    try:
        root, label = mutate(seed, operator, rng, case_dir)
        label = f"{label} (case {case_seed})"
        before = _digest(case_dir)
        cwd = os.getcwd()
        os.chdir(case_dir)  # anything written relative to the cwd shows in the folder's digest
        try:
            got = read_counts(root)
        except BaseException as err:
            tb = traceback.format_exception(err)
            return Outcome(seed.name, operator, label, "traceback", "".join(tb[-3:]).strip())
        finally:
            os.chdir(cwd)
        after = _digest(case_dir)
        if set(after) != set(before):
            return Outcome(seed.name, operator, label, "wrote_outside", str(sorted(set(after) ^ set(before))))
        if after != before:
            return Outcome(seed.name, operator, label, "input_changed")
        kind, detail = judge(seed.counts, got)
        frames = got.frames if isinstance(got, Counts) else 0
        return Outcome(seed.name, operator, label, kind, detail, frames)
    finally:
        shutil.rmtree(case_dir, ignore_errors=True)


def _worker(conn: Connection, seeds: dict[str, Seed], work: Path) -> None:
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)  # libpng and friends print every damaged image; the outcome says it
    while True:
        task = conn.recv()
        if task is None:
            return
        seed_name, operator, case_seed = task
        conn.send(run_case(seeds[seed_name], operator, case_seed, work))


@dataclass
class _Slot:
    process: Any
    conn: Connection
    task: tuple[str, str, int] | None = None
    started: float = 0.0


@dataclass
class Pool:
    """Worker processes that each read one case at a time; a case past ``timeout_s`` is a
    ``hang`` (its worker is killed and replaced)."""

    seeds: dict[str, Seed]
    work: Path
    workers: int = 2
    timeout_s: float = 20.0
    _slots: list[_Slot] = field(default_factory=list)

    def _spawn(self) -> _Slot:
        ctx = multiprocessing.get_context("spawn")  # not fork: the parent may hold torch/OpenMP threads
        parent, child = ctx.Pipe()
        process = ctx.Process(target=_worker, args=(child, self.seeds, self.work), daemon=True)
        process.start()
        child.close()
        return _Slot(process, parent)

    def run(self, tasks: Sequence[tuple[str, str, int]], on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
        import time

        todo = list(reversed(tasks))
        out: list[Outcome] = []
        self._slots = [self._spawn() for _ in range(max(1, min(self.workers, len(tasks))))]
        try:
            while todo or any(s.task for s in self._slots):
                for slot in self._slots:
                    if slot.task is None and todo:
                        slot.task = todo.pop()
                        slot.started = time.monotonic()
                        slot.conn.send(slot.task)
                busy = [s for s in self._slots if s.task is not None]
                ready = wait([s.conn for s in busy], timeout=1.0)
                now = time.monotonic()
                for k, slot in enumerate(self._slots):
                    if slot.task is None:
                        continue
                    result: Outcome | None = None
                    if slot.conn in ready:
                        try:
                            result = slot.conn.recv()
                        except EOFError:  # the worker died (a crash in native code)
                            seed, op, _ = slot.task
                            result = Outcome(seed, op, str(slot.task[2]), "traceback", "worker died")
                            self._replace(k)
                    elif now - slot.started > self.timeout_s:
                        seed, op, _ = slot.task
                        result = Outcome(seed, op, str(slot.task[2]), "hang", f"over {self.timeout_s} s")
                        self._replace(k)
                    if result is not None:
                        self._slots[k].task = None
                        out.append(result)
                        if on_done is not None:
                            on_done(result)
        finally:
            for slot in self._slots:
                if slot.process.is_alive():
                    slot.conn.send(None)
                slot.process.join(5)
                if slot.process.is_alive():
                    slot.process.kill()
        return out

    def _replace(self, k: int) -> None:
        old = self._slots[k]
        old.process.kill()
        old.process.join(5)
        self._slots[k] = self._spawn()


def tasks(n: int, seed: int = 0, seeds: Sequence[str] = tuple(SEEDS)) -> Iterator[tuple[str, str, int]]:
    """``n`` cases spread over the seeds and operators, reproducible from ``seed``."""
    rng = random.Random(seed)
    for k in range(n):
        yield seeds[k % len(seeds)], OPERATORS[(k // len(seeds)) % len(OPERATORS)], rng.getrandbits(32)
