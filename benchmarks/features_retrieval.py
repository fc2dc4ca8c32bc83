"""Retrieval recall@1/5/30 on every bench case: VLAD variants against mean pooling.

Map frames are the database, query frames the queries. A map frame is a right answer for a
query when, by the ground-truth poses, their viewing directions differ by less than 30 deg and
their camera centres are closer than 0.5 D (D = the case's scene scale). Queries without any
right map frame are left out and counted. Local features come from the given preset
(default ``xfeat-512``, the default recipe's) and are cached in ``--work-dir``.

    python benchmarks/features_retrieval.py [--bench-dir DIR] [--preset xfeat-512]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from features_common import (
    CASES_WITH_SPLIT,
    RESULTS,
    add_common_args,
    bench_dir,
    environment,
    manifest,
    read_frames,
    read_tum,
    table,
    write_results,
)
from numpy.typing import NDArray

from logproc.frontend.feature_cache import extract_features
from logproc.frontend.features import PRESETS, Features, config_fingerprint, make_extractor
from logproc.frontend.retrieve import build_retrieval
from logproc.geometry import Pose

KS = (1, 5, 30)

#: name -> (registry name, parameters)
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "vlad": ("vlad", {}),
    "vlad-32": ("vlad", {"num_clusters": 32}),
    "vlad-64": ("vlad", {"num_clusters": 64}),
    "vlad-pca": ("vlad", {"pca_dim": 64}),
    "vlad-no-rn": ("vlad", {"residual_norm": False}),
    "mean": ("mean", {}),
}


def positives(
    queries: list[Pose],
    database: list[Pose],
    scale: float,
    *,
    max_angle_deg: float = 30.0,
    max_dist: float = 0.5,
) -> NDArray[np.bool_]:
    """(Q, N): map frame n is a right answer for query q (viewing direction and centre close)."""
    zq = np.stack([p.rotation[:, 2] for p in queries])  # optical axes in the world
    zd = np.stack([p.rotation[:, 2] for p in database])
    cq = np.stack([p.translation for p in queries])
    cd = np.stack([p.translation for p in database])
    angle_ok = zq @ zd.T > np.cos(np.radians(max_angle_deg))
    dist_ok = np.linalg.norm(cq[:, None] - cd[None], axis=2) < max_dist * scale
    result: NDArray[np.bool_] = angle_ok & dist_ok
    return result


def features_of(
    path: Path, preset: str, work: Path, quiet: bool
) -> tuple[list[int], list[Features]]:
    frames = read_frames(path)
    config = PRESETS[preset]
    cache_path = work / f"{path.parent.name}-{path.stem}-{preset}-{config_fingerprint(config)}.h5"
    with extract_features(frames, make_extractor(config), cache_path, quiet=quiet) as cache:
        return [f.stamp_ns for f in frames], [cache.get(str(f.stamp_ns)) for f in frames]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--preset", default="xfeat-512", choices=sorted(PRESETS))
    parser.add_argument("--cases", nargs="+", default=list(CASES_WITH_SPLIT))
    parser.add_argument(
        "--work-dir", type=Path, default=Path(tempfile.gettempdir()) / "logproc-features-bench"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quiet", "-q", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bench = bench_dir(args.bench_dir)
    cases = manifest(bench)["cases"]
    args.work_dir.mkdir(parents=True, exist_ok=True)
    env = environment(args.threads)
    results = []
    rows = []
    for case in args.cases:
        info = cases[case]
        scale = float(info["scene_scale"]["D"])
        map_stamps, map_feats = features_of(
            bench / case / info["files"]["map"], args.preset, args.work_dir, args.quiet
        )
        q_stamps, q_feats = features_of(
            bench / case / info["files"]["query"], args.preset, args.work_dir, args.quiet
        )
        map_gt = read_tum(bench / case / info["files"]["map_gt"])
        q_gt = read_tum(bench / case / info["files"]["query_gt"])
        pos = positives([q_gt[s] for s in q_stamps], [map_gt[s] for s in map_stamps], scale)
        has_pos = pos.any(axis=1)
        entry: dict[str, Any] = {
            "case": case,
            "n_map": len(map_feats),
            "n_query": len(q_feats),
            "queries_with_a_right_map_frame": int(has_pos.sum()),
            "mean_right_map_frames": round(float(pos.sum(axis=1)[has_pos].mean()), 2)
            if has_pos.any()
            else 0,
            "recall": {},
        }
        for variant, (name, params) in VARIANTS.items():
            index = build_retrieval(
                map_feats, [str(s) for s in map_stamps], name, seed=args.seed, **params
            )
            top, _ = index.query(q_feats, max(KS))
            hits = np.take_along_axis(pos, top, axis=1)  # (Q, k): retrieved frame is right
            recall = {
                f"@{k}": round(float(hits[has_pos, :k].any(axis=1).mean()), 4)
                if has_pos.any()
                else None
                for k in KS
            }
            entry["recall"][variant] = recall
            rows.append(
                [case, variant, f"{has_pos.sum()}/{len(q_feats)}", *(recall[f"@{k}"] for k in KS)]
            )
        results.append(entry)
        for row in rows[-len(VARIANTS) :]:
            print(table([row], HEADER).splitlines()[-1], flush=True)
    print()
    print(table(rows, HEADER))
    write_results(
        args.out or RESULTS / f"features_retrieval_{args.preset}.json",
        {
            "preset": args.preset,
            "criterion": {"max_angle_deg": 30.0, "max_centre_distance": "0.5 D"},
            "variants": {k: {"descriptor": v[0], **v[1]} for k, v in VARIANTS.items()},
            "seed": args.seed,
            "environment": env,
            "results": results,
        },
    )


HEADER = ["case", "descriptor", "queries", "R@1", "R@5", "R@30"]

if __name__ == "__main__":
    main()
