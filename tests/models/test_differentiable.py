"""The gradient-carrying frozen detector + matcher and the homography supervision."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch
from kornia.feature.xfeat import XFeat

from logproc.models.differentiable import (
    IGNORE,
    UNMATCHED,
    FrontEndConfig,
    assignment_nll,
    homography_ground_truth,
    make_front_end,
    warp_points,
)
from logproc.models.enhancer import EnhancerConfig, ResidualEnhancer
from logproc.models.weights import weight_path


@pytest.fixture(scope="module")
def front_end() -> torch.nn.Module:
    torch.set_num_threads(1)
    return make_front_end(FrontEndConfig(max_keypoints=128))


MakeImage = Callable[..., torch.Tensor]


def test_grad_xfeat_equals_stock_xfeat(
    front_end: torch.nn.Module, textured_tensor: MakeImage
) -> None:
    image = textured_tensor()
    stock = XFeat(top_k=128)
    stock.net.load_state_dict(torch.load(weight_path("xfeat"), weights_only=True))
    reference = stock.eval().detectAndCompute(image)[0]
    features = front_end(image.clone().requires_grad_(True))[0]
    assert len(features) > 50
    assert torch.equal(features.keypoints, reference["keypoints"])
    assert torch.allclose(features.descriptors, reference["descriptors"], atol=1e-5)
    assert features.descriptors.requires_grad  # stock XFeat returns inference tensors


def test_gradients_reach_enhancer_through_frozen_matcher(
    front_end: torch.nn.Module, textured_tensor: MakeImage
) -> None:
    torch.manual_seed(0)
    enhancer = ResidualEnhancer(EnhancerConfig(channels=8, downscale=2))
    with torch.no_grad():  # a non-zero tail, so the gradient reaches every layer at once
        enhancer.tail.weight.normal_(0, 0.01)
    frozen_before = {k: v.clone() for k, v in front_end.state_dict().items()}
    optimizer = torch.optim.Adam(enhancer.parameters(), lr=1e-3)
    x = torch.cat([textured_tensor(0), textured_tensor(0)])
    for _ in range(2):
        f0, f1 = front_end(enhancer(x))
        la = front_end.log_assignment(f0, f1)
        matches = torch.arange(min(len(f0), len(f1)))
        loss, _ = assignment_nll(la, matches, matches[: len(f1)])
        optimizer.zero_grad()
        loss.backward()
        for name, param in enhancer.named_parameters():
            assert param.grad is not None and param.grad.abs().sum() > 0, name
        optimizer.step()
    assert all(not p.requires_grad and p.grad is None for p in front_end.parameters())
    for key, value in front_end.state_dict().items():
        assert torch.equal(value, frozen_before[key]), key  # frozen, BatchNorm stats included
    assert not front_end.training


def test_matcher_matches_an_image_with_itself(
    front_end: torch.nn.Module, textured_tensor: MakeImage
) -> None:
    with torch.no_grad():
        f = front_end(textured_tensor(3))[0]
        indices, scores = front_end.matcher.match(f, f)
    assert len(indices) > 0.8 * len(f)
    assert (indices[:, 0] == indices[:, 1]).float().mean() > 0.95
    assert torch.all(scores > 0.1)


def test_early_layers_option_runs_fewer_layers(textured_tensor: MakeImage) -> None:
    few = make_front_end(FrontEndConfig(max_keypoints=64, matcher_layers=2))
    assert few.matcher.n_layers == 2
    with torch.no_grad():
        f = few(textured_tensor(1))[0]
        la = few.log_assignment(f, f)
    assert la.shape == (len(f) + 1, len(f) + 1)


def test_homography_ground_truth_labels() -> None:
    rng = np.random.default_rng(0)
    kp0 = torch.from_numpy(rng.uniform(10, 90, (40, 2)))
    homography = torch.tensor([[0.9, 0.1, 5.0], [-0.05, 1.1, -3.0], [1e-4, 0.0, 1.0]])
    kp1 = warp_points(kp0, homography.double())
    kp1[:5] += 20.0  # these five have no counterpart any more
    kp1 = torch.cat([kp1, torch.tensor([[500.0, 500.0]], dtype=torch.float64)])  # outside
    m0, m1 = homography_ground_truth(kp0, kp1, homography, (100, 100), (100, 100))
    assert torch.equal(m0[5:], torch.arange(5, 40))
    assert torch.equal(m1[5:40], torch.arange(5, 40))
    assert torch.all((m0[:5] == UNMATCHED) | (m0[:5] == IGNORE))
    assert (m0[:5] == UNMATCHED).sum() >= 3
    assert m1[40] == UNMATCHED


def test_assignment_nll_prefers_the_true_assignment() -> None:
    m = n = 4
    matches = torch.tensor([0, 1, -1, -1])
    matches1 = torch.tensor([0, 1, -1, -1])
    good = torch.full((m + 1, n + 1), -20.0)
    good[0, 0] = good[1, 1] = good[2, n] = good[3, n] = good[m, 2] = good[m, 3] = 0.0
    uniform = torch.full((m + 1, n + 1), float(np.log(1 / (n + 1))))
    low, stats = assignment_nll(good, matches, matches1)
    high, _ = assignment_nll(uniform, matches, matches1)
    assert low.item() == pytest.approx(0.0)
    assert high.item() == pytest.approx(np.log(n + 1), rel=1e-5)
    assert stats["num_pos"] == 2 and stats["num_neg"] == 4


def test_aliked_option_carries_gradients(textured_tensor: MakeImage) -> None:
    front = make_front_end(FrontEndConfig(extractor="aliked", max_keypoints=64))
    x = textured_tensor(2, (96, 128)).requires_grad_(True)
    f = front(x)[0]
    la = front.log_assignment(f, f)
    loss, _ = assignment_nll(la, torch.arange(len(f)), torch.arange(len(f)))
    loss.backward()
    assert len(f) == 64
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert all(not p.requires_grad for p in front.parameters())
