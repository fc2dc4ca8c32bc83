"""Feature cache: hloc layout, resume after a kill, skip, overwrite, foreign configs refused."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import h5py
import numpy as np
import pytest

from logproc.errors import FeatureError
from logproc.frontend.config import FeaturesConfig
from logproc.frontend.feature_cache import FeatureCache, extract_features
from logproc.frontend.features import Features, config_fingerprint
from logproc.records import Frame


class CountingExtractor:
    """A fast stand-in: features derived from the image, and a count of the calls."""

    name = "sift"
    descriptor_dim = 8

    def __init__(self, config: FeaturesConfig | None = None) -> None:
        self.config = config or FeaturesConfig(extractor="sift", max_keypoints=16)
        self.calls = 0

    def extract(self, image: np.ndarray) -> Features:
        self.calls += 1
        value = float(image.mean())
        n = 5 + int(value) % 7
        kp = np.stack([np.arange(n), np.full(n, value)], axis=1).astype(np.float32)
        desc = np.full((n, self.descriptor_dim), value, np.float32)
        return Features(kp, np.linspace(1, 0, n, dtype=np.float32), desc, (image.shape[1], image.shape[0]))

    def extract_batch(self, images: Sequence[np.ndarray]) -> list[Features]:
        return [self.extract(i) for i in images]


def make_frames(n: int) -> list[Frame]:
    return [
        Frame(
            index=i,
            stamp_ns=1_700_000_000_000_000_000 + i * 100_000_000,
            log_time_ns=1_700_000_000_000_000_000 + i * 100_000_000,
            topic="/camera/image",
            frame_id="camera",
            image=np.full((24, 32), 10 * i + 3, np.uint8),
        )
        for i in range(n)
    ]


def test_hloc_layout_and_round_trip(tmp_path: Path) -> None:
    frames = make_frames(3)
    extractor = CountingExtractor()
    path = tmp_path / "feats.h5"
    with extract_features(frames, extractor, path, quiet=True) as cache:
        assert len(cache) == 3
        assert cache.names() == [str(f.stamp_ns) for f in frames]
        assert cache.config["max_keypoints"] == 16 and cache.config["extractor"] == "sift"
        assert "kornia" in cache.versions
    with h5py.File(path, "r") as f:
        group = f[str(frames[1].stamp_ns)]
        n = group["keypoints"].shape[0]
        assert group["keypoints"].shape == (n, 2)
        assert group["descriptors"].shape == (8, n)  # hloc: (D, N)
        assert group["scores"].shape == (n,)
        assert list(group["image_size"][()]) == [32, 24]  # (W, H)
    with FeatureCache(path, None, mode="r") as cache:
        got = cache.get(str(frames[1].stamp_ns))
        want = extractor.extract(frames[1].image)
        np.testing.assert_array_equal(got.keypoints, want.keypoints)
        np.testing.assert_array_equal(got.descriptors, want.descriptors)
        assert got.image_size == (32, 24)
        with pytest.raises(FeatureError, match="read-only"):
            cache.put("x", want)


def test_keep_only_drops_the_entries_of_frames_gone(tmp_path: Path) -> None:
    frames = make_frames(4)
    path = tmp_path / "feats.h5"
    with extract_features(frames, CountingExtractor(), path, quiet=True) as cache:
        keep = [str(frames[0].stamp_ns), str(frames[2].stamp_ns)]
        assert cache.keep_only([*keep, "never-there"]) == 2
        assert cache.names() == keep
    with h5py.File(path, "r") as f:
        assert sorted(f) == sorted(keep)
    with FeatureCache(path, None, mode="r") as cache, pytest.raises(FeatureError, match="read-only"):
        cache.keep_only([])


def test_killed_run_resumes_and_skips_finished_frames(tmp_path: Path) -> None:
    frames = make_frames(5)
    path = tmp_path / "feats.h5"

    def killed_after_three() -> Iterator[Frame]:
        for i, frame in enumerate(frames):
            if i == 3:
                raise KeyboardInterrupt
            yield frame

    first = CountingExtractor()
    with pytest.raises(KeyboardInterrupt):
        extract_features(killed_after_three(), first, path, quiet=True)
    assert first.calls == 3
    second = CountingExtractor()
    with extract_features(frames, second, path, quiet=True) as cache:
        assert len(cache) == 5
    assert second.calls == 2  # only the frames the killed run did not finish
    third = CountingExtractor()
    extract_features(frames, third, path, quiet=True).close()
    assert third.calls == 0
    fourth = CountingExtractor()
    extract_features(frames, fourth, path, overwrite=True, quiet=True).close()
    assert fourth.calls == 5


def test_frame_cut_off_mid_write_is_redone(tmp_path: Path) -> None:
    frames = make_frames(2)
    path = tmp_path / "feats.h5"
    extract_features(frames, CountingExtractor(), path, quiet=True).close()
    with h5py.File(path, "a") as f:  # as if killed before the completion mark
        del f[str(frames[1].stamp_ns)].attrs["logproc_complete"]
    extractor = CountingExtractor()
    with extract_features(frames, extractor, path, quiet=True) as cache:
        assert str(frames[1].stamp_ns) in cache
    assert extractor.calls == 1


def test_cache_of_another_configuration_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "feats.h5"
    frames = make_frames(2)
    extract_features(frames, CountingExtractor(), path, quiet=True).close()
    other = CountingExtractor(FeaturesConfig(extractor="sift", max_keypoints=32))
    with pytest.raises(FeatureError) as info:
        extract_features(frames, other, path, quiet=True)
    line = info.value.one_line()
    assert str(path) in line and "another configuration" in line and "--overwrite" in line
    # overwrite replaces it
    with extract_features(frames, other, path, overwrite=True, quiet=True) as cache:
        assert cache.fingerprint == config_fingerprint(other.config)


def test_damaged_or_foreign_files_give_one_line_errors(tmp_path: Path) -> None:
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not an hdf5 file")
    with pytest.raises(FeatureError, match="cannot open"):
        FeatureCache(junk, "abc")
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.create_dataset("x", data=np.zeros(3))
    with pytest.raises(FeatureError, match="not a logproc feature cache"):
        FeatureCache(foreign, "abc")
    with pytest.raises(FeatureError, match="no such feature cache"):
        FeatureCache(tmp_path / "missing.h5", None, mode="r")
    with FeatureCache(tmp_path / "new.h5", "abc") as cache, pytest.raises(FeatureError, match="no features"):
        cache.get("123")


def test_a_cache_another_process_is_writing_says_so(tmp_path: Path) -> None:
    """HDF5 locks a file its writer holds: a second process (two runs building one map) is
    told to wait for the other, not to delete a cache that is being written."""
    import subprocess
    import sys

    path = tmp_path / "busy.h5"
    with FeatureCache(path, "abc"):
        pass
    holder = subprocess.Popen(
        [sys.executable, "-c", f"import h5py, sys; f = h5py.File({str(path)!r}, 'a'); print('open', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "open"
        with pytest.raises(FeatureError, match="cannot open") as caught:
            FeatureCache(path, "abc")
        line = caught.value.one_line()
        assert str(path) in line and "another process is writing it" in line and "delete" not in line
    finally:
        holder.communicate("")
    with FeatureCache(path, "abc") as cache:  # the writer gone, it opens
        assert cache.fingerprint == "abc"
