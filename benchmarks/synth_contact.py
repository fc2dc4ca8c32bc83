"""Contact sheets of the simulator, one PNG per environment: benchmarks/synth_contact_<env>.png.

Rows: strength 0 (clean), the default (1) and 2; columns: two map frames, two mission frames.
Prints the path and size of each sheet. Usage:
    python benchmarks/synth_contact.py [--envs underwater,planetary,indoor,clear] [--size 640x480]
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import cv2
import numpy as np

from logproc.synth.environment import ENVIRONMENTS
from logproc.synth.mission import SynthConfig, render_frame
from logproc.synth.plan import build_site, plan_simulation

MAX_BYTES = 500_000


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
    out[: th + 8, : tw + 8] //= 3
    cv2.putText(
        out, text, (4, th + 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA
    )
    return out


def _shrink(img: np.ndarray, width: int = 240) -> np.ndarray:
    scale = width / img.shape[1]
    return np.asarray(cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))


def sheet(env: str, width: int, height: int, frames: int, seed: int) -> list[list[np.ndarray]]:
    cfg = SynthConfig(env=env, frames=frames, width=width, height=height, seed=seed)
    plan = plan_simulation(cfg)
    scene = build_site(plan)
    picks_map = [frames // 4, (3 * frames) // 4]
    picks_mission = [frames // 3, (2 * frames) // 3]
    rows = []
    for strength in (0.0, 1.0, 2.0):
        row = []
        for label, traj, times, picks, code in (
            ("map", plan.map_traj, plan.map_times_s, picks_map, 1),
            ("mission", plan.mission_traj, plan.mission_times_s, picks_mission, 2),
        ):
            for i in picks:
                img = render_frame(scene, plan, traj, float(times[i]), i, code, strength)
                row.append((img, f"{env} {label} #{i} s={strength:g}"))
        rows.append(row)
    return [[_label(_shrink(img), text) for img, text in row] for row in rows]


def write_sheet(rows: list[list[np.ndarray]], path: Path, thumb_w: int = 240) -> int:
    """Grid of thumbnails as an adaptive-palette PNG (noisy frames compress badly as RGB),
    shrunk until it fits in MAX_BYTES."""
    from PIL import Image

    while True:
        scale = thumb_w / rows[0][0].shape[1]
        grid = np.vstack(
            [
                np.hstack(
                    [
                        cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                        for img in row
                    ]
                )
                for row in rows
            ]
        )
        buf = io.BytesIO()
        Image.fromarray(grid).quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
            buf, format="PNG", optimize=True
        )
        data = buf.getvalue()
        if len(data) <= MAX_BYTES or thumb_w <= 120:
            path.write_bytes(data)
            return len(data)
        thumb_w = int(thumb_w * 0.9)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default=",".join(ENVIRONMENTS))
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out-dir", default=str(Path(__file__).parent))
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    for env in args.envs.split(","):
        rows = sheet(env, width, height, args.frames, args.seed)
        path = Path(args.out_dir) / f"synth_contact_{env}.png"
        size = write_sheet(rows, path)
        print(f"{path}: {size / 1000:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
