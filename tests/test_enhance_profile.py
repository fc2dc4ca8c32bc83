"""``logproc enhance`` copies every input channel: the output's MCAP profile follows them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from logproc.cli import main
from logproc.geometry import Camera
from logproc.io import RecordingWriter, open_recording

T0, DT = 1_700_000_000_000_000_000, 100_000_000


def _profile(path: Path) -> str:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return str(make_reader(f).get_header().profile)


def test_a_json_channel_beside_ros_images_gives_no_profile(tmp_path: Path) -> None:
    rec = tmp_path / "mixed.mcap"
    with RecordingWriter(rec, "mcap-ros2", profile="") as w:
        for i in range(2):
            t = T0 + i * DT
            w.write_camera_info("/camera/camera_info", t, t, Camera(8, 6, 5, 5, 3.5, 2.5), "camera")
            w.write_image("/camera/image", t, t, np.full((6, 8), 40 * i, np.uint8), "camera")
            w.write_raw("/notes", schema_name="", schema_encoding="", schema_data=b"",
                        message_encoding="json", data=b'{"i": %d}' % i, log_time_ns=t,
                        publish_time_ns=t)
    assert _profile(rec) == ""
    out = tmp_path / "out.mcap"
    assert main(["enhance", str(rec), "-o", str(out), "--method", "clahe", "-q"]) == 0
    assert _profile(out) == ""
    with open_recording(out) as result:
        counts = {t.name: (t.encoding, t.count) for t in result.topics()}
    assert counts["/notes"] == ("json", 2) and counts["/camera/image/enhanced"] == ("cdr", 2)
    ros_only = tmp_path / "ros.mcap"
    assert main(["enhance", str(rec), "-o", str(ros_only), "--method", "none", "--no-copy", "-q"]) == 0
    assert _profile(ros_only) == "ros2"
