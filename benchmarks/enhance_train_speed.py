"""Training time of the default enhancer configuration on ~500 frames at <= 480 px.

Target: <= 10 min on the 2-core CPU. The data: a simulated underwater mission of ``--frames``
frames at 480x360 (``logproc.synth``, cached in ``--work-dir``), trained end to end with
``train_enhancer`` (frame loading, hashing, training, a checkpoint per epoch) and the default
:class:`~logproc.frontend.enhance.apply.TrainConfig`. Also prints the cost split of one training step
(enhancer forward, front end forward, backward + Adam) measured in the same run.

    python benchmarks/enhance_train_speed.py [--frames 500] [--threads 2] [--epochs 10]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from enhance_common import write_result


def step_split(config: object, image: np.ndarray, repeats: int = 8) -> dict[str, float]:
    """Median seconds of the parts of one training step (default config)."""
    from logproc.frontend.enhance.train import TrainConfig, _to_tensor
    from logproc.frontend.enhance.training_data import random_homography_pair
    from logproc.models.differentiable import (
        FrontEndConfig,
        assignment_nll,
        homography_ground_truth,
        make_front_end,
    )
    from logproc.models.enhancer import ResidualEnhancer

    assert isinstance(config, TrainConfig)
    device = torch.device("cpu")
    model = ResidualEnhancer(config.model)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    front = make_front_end(FrontEndConfig(config.extractor, config.max_keypoints), device)
    rng = np.random.default_rng(0)
    parts: dict[str, list[float]] = {
        "enhancer_forward": [],
        "front_end_forward": [],
        "backward_adam": [],
    }
    for i in range(repeats + 1):
        v0, v1, h = random_homography_pair(image, config.crop, rng, config)
        x = torch.stack([_to_tensor(v0, device), _to_tensor(v1, device)])
        t0 = time.perf_counter()
        y = model(x)
        t1 = time.perf_counter()
        f0, f1 = front(y)
        m0, m1 = homography_ground_truth(
            f0.keypoints, f1.keypoints, torch.from_numpy(h), f1.image_size, f0.image_size
        )
        nll, _ = assignment_nll(front.log_assignment(f0, f1), m0, m1)
        loss = nll + ((y - x) ** 2).mean()
        t2 = time.perf_counter()
        opt.zero_grad()
        loss.backward()
        opt.step()
        t3 = time.perf_counter()
        if i:  # the first step warms up
            parts["enhancer_forward"].append(t1 - t0)
            parts["front_end_forward"].append(t2 - t1)
            parts["backward_adam"].append(t3 - t2)
    return {k: float(np.median(v)) for k, v in parts.items()}


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--work-dir", type=Path, default=Path("/tmp/logproc-enhance-bench"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from logproc.frontend.enhance.train import TrainConfig, train_enhancer
    from logproc.frontend.enhance.training_data import load_training_frames
    from logproc.synth.mission import SynthConfig, simulate

    sim_dir = args.work_dir / f"underwater-{args.frames}"
    t0 = time.perf_counter()
    sim = simulate(
        SynthConfig(env="underwater", frames=args.frames, width=480, height=360, seed=args.seed),
        sim_dir,
        quiet=False,
    )
    sim_s = time.perf_counter() - t0
    config = dataclasses.replace(TrainConfig(), epochs=args.epochs, device="cpu")
    images, _ = load_training_frames([sim.mission_path], size=config.size, max_frames=4, quiet=True)
    split = step_split(config, images[0])

    out = args.work_dir / "enhancer-speed.pt"
    out.unlink(missing_ok=True)
    t0 = time.perf_counter()
    train_enhancer([sim.mission_path], config, out, resume=False, quiet=False)
    train_s = time.perf_counter() - t0
    from logproc.models.enhancer import load_checkpoint

    ck = load_checkpoint(out)
    steps = ck.step
    result = {
        "what": "enhancer training time, default config, simulated underwater mission",
        "command": " ".join(["python", *sys.argv]),
        "frames": ck.data.frame_count,
        "image_size": "480x360",
        "epochs": ck.epoch,
        "steps": steps,
        "train_s": round(train_s, 1),
        "train_min": round(train_s / 60, 2),
        "target_min": 10.0,
        "meets_target": train_s <= 600,
        "s_per_step": round(train_s / max(steps, 1), 4),
        "loss_per_epoch": [round(x, 4) for x in ck.loss_history],
        "step_split_s": {k: round(v, 4) for k, v in split.items()},
        "simulate_s": round(sim_s, 1),
        "threads": args.threads,
        "cpu": platform.processor() or platform.machine(),
        "config": config.to_dict(),
        "load_average": [round(x, 2) for x in __import__("os").getloadavg()],
    }
    print(
        f"trained {ck.data.frame_count} frames, {ck.epoch} epochs, {steps} steps in "
        f"{train_s / 60:.2f} min ({train_s / max(steps, 1):.3f} s/step; target <= 10 min)"
    )
    total = sum(split.values())
    print(
        "one step: "
        + ", ".join(f"{k} {v * 1000:.0f} ms ({v / total:.0%})" for k, v in split.items())
    )
    print(f"loss per epoch: {result['loss_per_epoch']}")
    path = write_result("enhance_train_speed.json", result)
    print(f"-> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
