"""Writing output files so that nothing half-written is ever left under the final name, and
no command ever writes over one of its own inputs."""

from __future__ import annotations

import errno
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from logproc.errors import LogprocError, WriterError

PathLike = str | Path


def output_target(path: PathLike) -> Path:
    """The file a write to ``path`` lands in: symlinks followed, so the link itself stays."""
    return Path(os.path.realpath(path))


def _kind(path: Path) -> str | None:
    """``None`` (missing), ``file``, ``dir``, ``stream`` (character device / FIFO), ``other``."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return None
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "dir"
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return "stream"
    return "other"


@contextmanager
def atomic_output(path: PathLike) -> Iterator[BinaryIO]:
    """A binary file that replaces ``path`` only when the block ends without an error: a
    temporary file in the same folder (so the rename is atomic), mode 0644, then a rename.

    A symlink's target is replaced (the link stays); a character device or FIFO
    (``/dev/null``, a pipe) is written directly, since it cannot be replaced. Anything else
    that is not a regular file (a folder, a socket, a block device) raises. Raises
    ``OSError``; callers turn it into their subsystem's error."""
    target = output_target(path)
    kind = _kind(target)
    if kind == "dir":
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    if kind == "other":
        raise OSError(errno.EINVAL, "not a regular file, a device or a pipe", str(path))
    if kind == "stream":
        with target.open("wb") as handle:
            yield handle
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
        os.chmod(tmp, 0o644)  # mkstemp creates 0600
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_atomic(path: PathLike, data: bytes | str) -> None:
    """``data`` (str: UTF-8) into ``path`` through :func:`atomic_output`."""
    with atomic_output(path) as handle:
        handle.write(data.encode() if isinstance(data, str) else data)


def install(tmp: PathLike, path: PathLike) -> None:
    """Move a finished temporary file onto ``path`` with the rules of :func:`atomic_output`
    (a symlink's target replaced, a device or FIFO written through, nothing else replaced).
    ``tmp`` is gone afterwards. Raises ``OSError``."""
    tmp, target = Path(tmp), output_target(path)
    kind = _kind(target)
    try:
        if kind == "stream":
            with tmp.open("rb") as src, target.open("wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
            return
        if kind == "dir":
            raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
        if kind == "other":
            raise OSError(errno.EINVAL, "not a regular file, a device or a pipe", str(path))
        try:
            os.replace(tmp, target)
        except OSError as err:
            if err.errno != errno.EXDEV:  # a link into another file system: copy, then rename
                raise
            with atomic_output(target) as dst, tmp.open("rb") as src:
                shutil.copyfileobj(src, dst, 1 << 20)
    finally:
        tmp.unlink(missing_ok=True)


# -- outputs that are inputs -----------------------------------------------------------------


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _inside(child: Path, parent: Path) -> bool:
    """``child`` lies strictly inside the folder ``parent`` (after resolving links)."""
    c, p = Path(os.path.realpath(child)), Path(os.path.realpath(parent))
    return c != p and c.is_relative_to(p)


def _input_paths(inputs: Iterable[PathLike | None]) -> list[Path]:
    out: list[Path] = []
    for value in inputs:
        if value is None or str(value) == "":
            continue
        p = Path(value)
        out.append(p)
        if p.name == "metadata.yaml" or (p.suffix == ".db3" and (p.parent / "metadata.yaml").is_file()):
            out.append(p.parent)  # a ROS 2 bag given by one of its files: the folder is the input
    return out


def check_outputs(
    inputs: Iterable[PathLike | None],
    files: Iterable[PathLike | None] = (),
    folders: Iterable[PathLike | None] = (),
    *,
    error: type[LogprocError] = WriterError,
) -> None:
    """Refuse, before any work, an output that would overwrite an input.

    ``files`` are outputs replaced as a whole (a file, or a ROS 2 bag folder): refused when one
    is an input (the same file after resolving links), holds an input, or already exists inside
    an input folder. ``folders`` are output folders written into (a map, a work dir): refused
    when one is an input or an existing file. Raises ``error`` naming the output."""
    ins = _input_paths(inputs)
    hint = "choose another output path"
    for value in files:
        if value is None:
            continue
        out = Path(value)
        for inp in ins:
            if _same(out, inp):
                raise error(f"the output would overwrite the input {inp}", path=out, hint=hint)
            if _inside(inp, out):
                raise error(f"the output would replace the folder holding the input {inp}", path=out, hint=hint)
            if inp.is_dir() and _inside(out, inp) and os.path.lexists(out):
                raise error(f"the output would overwrite a file of the input {inp}", path=out, hint=hint)
    for value in folders:
        if value is None:
            continue
        out = Path(value)
        for inp in ins:
            if _same(out, inp):
                raise error(f"the output folder is the input {inp} (it would be overwritten)", path=out, hint=hint)
        if out.exists() and not out.is_dir():
            raise error("the output folder is a file", path=out, hint="give a folder path (it is created)")


# -- OSError -> one line ---------------------------------------------------------------------

_H5_FILENAME = re.compile(r"filename = '([^']*)'")
_H5_ERRNO = re.compile(r"errno = (\d+)")


def describe_os_error(err: OSError) -> tuple[str | None, str]:
    """(the file, the problem) of an ``OSError``, also of h5py's, which put both in the text."""
    text = " ".join((err.strerror or str(err)).split())
    name = err.filename
    if name is None:
        m = _H5_FILENAME.search(text)
        name = m.group(1) if m else None
    if lock_held(err):
        problem = "the file is locked by another process"
    elif err.strerror and "errno = " not in err.strerror:
        problem = err.strerror
    elif m := _H5_ERRNO.search(text):
        problem = f"{text.split('(')[0].strip()} ({os.strerror(int(m.group(1)))})"
    else:
        problem = text or type(err).__name__
    return (None if name is None else str(name)), problem


def lock_held(err: OSError) -> bool:
    """True for the error HDF5 gives when another process holds the file open."""
    return "unable to lock" in str(err).lower()


#: The hint for a file another run holds (the feature caches' HDF5 lock).
LOCK_HINT = "another logproc run is using it: wait for it to finish, or write to another output"
