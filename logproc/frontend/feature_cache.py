"""The feature cache: local features per frame in hloc's HDF5 layout, written incrementally.

Layout (readable by hloc's ``get_keypoints`` / ``get_descriptors``): one group per frame name
holding ``keypoints`` (N, 2) float32 (OpenCV pixel convention, as hloc), ``descriptors``
(D, N) float32, ``scores`` (N,) float32 and ``image_size`` (2,) = (W, H). The root attributes
record the extractor configuration, its fingerprint and the versions that produced it; a cache
of another configuration is refused. Each frame is flushed when written and marked complete
last, so a killed run keeps its finished frames and the next run resumes.

The cache is the incremental artefact itself, so it is written in place (not via a temporary
file); a frame interrupted mid-write lacks its completion mark and is redone.
"""

from __future__ import annotations

import errno
import json
from collections.abc import Callable, Iterable, Iterator, Mapping, Sized
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from logproc.errors import FeatureError
from logproc.frontend.features import (
    Extractor,
    Features,
    config_fingerprint,
    extractor_versions,
)
from logproc.progress import Progress
from logproc.records import Frame

__all__ = ["FeatureCache", "default_name", "extract_features"]

_COMPLETE = "logproc_complete"
_SOURCE = "logproc_source"  # digest of the image the features come from


def default_name(frame: Frame) -> str:
    """A frame's key in the cache: its ``header.stamp`` in nanoseconds."""
    return f"{frame.stamp_ns}"


def hdf5_open_hint(err: OSError, otherwise: str) -> str:
    """What to do about an HDF5 file that would not open: wait where another process holds its
    lock (HDF5 locks a file while one process writes it), else ``otherwise``."""
    if err.errno == errno.EAGAIN or "unable to lock file" in str(err):
        return ("another process is writing it (the same map or output being built beside this run): "
                "wait for that one to finish, or give this run its own folder")
    return otherwise


class FeatureCache:
    """Local features per frame name in one HDF5 file (hloc layout).

    ``config_fingerprint`` (see :func:`logproc.frontend.features.config_fingerprint`) must match
    the file's; ``None`` opens any cache read-only. ``mode``: ``"a"`` (create or append),
    ``"w"`` (start afresh, dropping what is there), ``"r"`` (read only).
    """

    def __init__(
        self,
        path: str | Path,
        config_fingerprint: str | None,
        *,
        mode: str = "a",
        config: Mapping[str, Any] | None = None,
        versions: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        if mode not in ("a", "w", "r"):
            raise ValueError(f"mode must be 'a', 'w' or 'r', got {mode!r}")
        if config_fingerprint is None and mode != "r":
            raise FeatureError("a feature cache opened for writing needs a config fingerprint", path=path)
        if mode == "r" and not self.path.is_file():
            raise FeatureError("no such feature cache", path=path, hint="run `logproc features` first")
        self.readonly = mode == "r"
        if mode != "r":
            self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file = h5py.File(self.path, mode)
        except OSError as err:
            raise FeatureError(
                f"cannot open the feature cache ({err})",
                path=path,
                hint=hdf5_open_hint(err, "it may be damaged or not an HDF5 file: delete it, or rerun with --overwrite"),
            ) from err
        attrs = self._file.attrs
        stored = attrs.get("logproc_fingerprint")
        if stored is None and len(self._file) == 0 and not self.readonly:
            attrs["logproc_fingerprint"] = config_fingerprint
            attrs["logproc_config"] = json.dumps(dict(config or {}), sort_keys=True)
            attrs["logproc_versions"] = json.dumps(dict(versions or {}), sort_keys=True)
            self._file.flush()
        elif stored is None:
            self._file.close()
            raise FeatureError(
                "the HDF5 file is not a logproc feature cache (no configuration recorded)",
                path=path,
                hint="choose another output path, or rerun with --overwrite",
            )
        elif config_fingerprint is not None and str(stored) != config_fingerprint:
            stored_config = attrs.get("logproc_config", "?")
            self._file.close()
            raise FeatureError(
                f"the feature cache was made with another configuration ({stored_config})",
                path=path,
                hint="use the same extractor settings, another output path, or --overwrite",
            )
        self.fingerprint = str(attrs["logproc_fingerprint"])

    # -- metadata ------------------------------------------------------------------------
    @property
    def config(self) -> dict[str, Any]:
        data = json.loads(str(self._file.attrs.get("logproc_config", "{}")))
        return dict(data)

    @property
    def versions(self) -> dict[str, str]:
        data = json.loads(str(self._file.attrs.get("logproc_versions", "{}")))
        return dict(data)

    # -- mapping -------------------------------------------------------------------------
    def __contains__(self, name: object) -> bool:
        if not isinstance(name, str) or name not in self._file:
            return False
        group = self._file[name]
        return isinstance(group, h5py.Group) and bool(group.attrs.get(_COMPLETE, False))

    def names(self) -> list[str]:
        """Names of the complete frames, in file order."""
        return [name for name in self._file if name in self]

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def get(self, name: str) -> Features:
        if name not in self:
            raise FeatureError(f"no features for frame {name!r} in the cache", path=self.path)
        group = self._file[name]
        image_size = np.asarray(group["image_size"]).astype(int)
        return Features(
            keypoints=np.asarray(group["keypoints"], dtype=np.float32),
            scores=np.asarray(group["scores"], dtype=np.float32),
            descriptors=np.asarray(group["descriptors"], dtype=np.float32).T,
            image_size=(int(image_size[0]), int(image_size[1])),
        )

    def holds(self, name: str, source: str) -> bool:
        """Whether the cache has complete features of ``name`` made from the image whose
        digest is ``source`` (features of another image under the same name do not count)."""
        return name in self and str(self._file[name].attrs.get(_SOURCE, "")) == source

    def put(self, name: str, features: Features, *, source: str = "") -> None:
        """Store (or replace) one frame's features and flush them to disk; ``source`` is the
        digest of the image they were extracted from (see :meth:`holds`)."""
        if self.readonly:
            raise FeatureError("the feature cache is open read-only", path=self.path)
        if name in self._file:
            del self._file[name]
        group = self._file.create_group(name)
        group.create_dataset("keypoints", data=features.keypoints)
        group.create_dataset("descriptors", data=np.ascontiguousarray(features.descriptors.T))
        group.create_dataset("scores", data=features.scores)
        group.create_dataset("image_size", data=np.asarray(features.image_size, dtype=np.int64))
        group.attrs[_SOURCE] = source
        # marked complete last: a frame cut off mid-write is redone on resume
        group.attrs[_COMPLETE] = True
        self._file.flush()

    def keep_only(self, names: Iterable[str]) -> int:
        """Delete every entry not in ``names`` (a rebuilt map's file holds only its frames);
        returns how many went."""
        if self.readonly:
            raise FeatureError("the feature cache is open read-only", path=self.path)
        keep = set(names)
        stale = [name for name in self._file if name not in keep]
        for name in stale:
            del self._file[name]
        self._file.flush()
        return len(stale)

    # -- lifetime ------------------------------------------------------------------------
    def close(self) -> None:
        if self._file.id.valid:
            self._file.close()

    def __enter__(self) -> FeatureCache:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def extract_features(
    frames: Iterable[Frame],
    extractor: Extractor,
    cache_path: str | Path,
    *,
    name_of: Callable[[Frame], str] = default_name,
    overwrite: bool = False,
    quiet: bool = False,
    total: int | None = None,
) -> FeatureCache:
    """Extract features of every frame into the cache at ``cache_path``; returns it open.

    Frames already in the cache are skipped unless ``overwrite`` (which starts the file
    afresh). A cache of another configuration is refused. ``total`` (frame count, when known)
    only feeds the progress line.
    """
    config = extractor.config
    cache = FeatureCache(
        cache_path,
        config_fingerprint(config),
        mode="w" if overwrite else "a",
        config={"extractor": extractor.name, **config.to_dict()},
        versions=extractor_versions(config),
    )
    if total is None and isinstance(frames, Sized):
        total = len(frames)
    try:
        with Progress(f"features {config.label}", total=total, quiet=quiet) as progress:
            for frame in frames:
                name = name_of(frame)
                if name in cache:
                    progress.advance(note="cached")
                    continue
                features = extractor.extract(frame.image)
                cache.put(name, features)
                progress.advance()
    except BaseException:
        cache.close()
        raise
    return cache


class FrameNamer:
    """Frame names from stamps (``"<stamp_ns>"``); a repeated stamp gets a ``-k`` suffix."""

    def __init__(self) -> None:
        self._seen: dict[int, int] = {}

    def __call__(self, stamp_ns: int) -> str:
        k = self._seen.get(stamp_ns, 0)
        self._seen[stamp_ns] = k + 1
        return f"{stamp_ns}" if k == 0 else f"{stamp_ns}-{k}"
