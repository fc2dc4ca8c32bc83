"""The enhance stage: classical baselines, the learned enhancer's training, resume."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from numpy.typing import NDArray

from logproc.errors import EnhanceError, RecipeError
from logproc.frontend.config import EnhanceConfig, EnhanceMethod
from logproc.frontend.enhance.apply import (
    ENHANCERS,
    ClaheEnhancer,
    GrayWorldEnhancer,
    LearnedEnhancer,
    enhance_frames,
    make_enhancer,
)
from logproc.frontend.enhance.train import (
    TrainConfig,
    _EpochSelection,
    pair_loss,
    train_enhancer_on_images,
    training_step,
)
from logproc.frontend.enhance.training_data import (
    estimate_noise_std,
    random_homography_pair,
    training_source,
)
from logproc.models.differentiable import FrontEndConfig, make_front_end
from logproc.models.enhancer import (
    Checkpoint,
    DataIdentity,
    EnhancerConfig,
    RecordingIdentity,
    ResidualEnhancer,
    enhance_array,
    gaussian_blur,
    load_checkpoint,
    save_checkpoint,
)
from logproc.records import Frame


@pytest.fixture(autouse=True)
def _few_threads() -> None:
    torch.set_num_threads(1)


def _murky(height: int = 192, width: int = 256, seed: int = 0) -> NDArray[np.uint8]:
    """A simulated murky frame: textured scene, red-first attenuation, veil, blur, noise."""
    rng = np.random.default_rng(seed)
    clean = np.zeros((height, width, 3), np.float32)
    for octave in range(1, 6):
        coarse = rng.uniform(0, 1, (2**octave + 1, 2**octave + 1, 3)).astype(np.float32)
        clean += cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC) / octave
    for _ in range(40):
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        colour = tuple(float(c) for c in rng.uniform(0, 2.5, 3))
        cv2.circle(clean, centre, int(rng.integers(3, 14)), colour, -1)
    clean = (clean - clean.min()) / (clean.max() - clean.min())
    transmission = np.array([0.25, 0.55, 0.6], np.float32)
    veil = np.array([0.05, 0.35, 0.4], np.float32)
    img = cv2.GaussianBlur(clean, (0, 0), 1.2) * transmission + veil * (1 - transmission)
    img += rng.normal(0, 0.015, img.shape).astype(np.float32)
    return np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)


def _small_config(**changes: object) -> TrainConfig:
    base = TrainConfig(
        epochs=1,
        lr=1e-3,
        crop=128,
        steps_per_epoch=3,
        max_keypoints=128,
        model=EnhancerConfig(channels=16, downscale=4),
        device="cpu",
        validation_pairs=0,
        validation_keypoints=256,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def front_end() -> torch.nn.Module:
    torch.set_num_threads(1)
    return make_front_end(FrontEndConfig(max_keypoints=128))


def test_registry_names_the_methods() -> None:
    assert list(ENHANCERS) == ["none", "clahe", "grayworld", "blur", "learned"]
    assert list(ENHANCERS) == list(typing.get_args(EnhanceMethod))  # the recipe's choices
    image = _murky()
    assert make_enhancer(EnhanceConfig()).enhance(image) is image
    with pytest.raises(RecipeError, match="unknown method"):
        EnhanceConfig(method="sharpen")  # type: ignore[arg-type]
    with pytest.raises(EnhanceError) as excinfo:
        make_enhancer(EnhanceConfig(method="learned"))
    assert "logproc enhancer train" in excinfo.value.one_line()


def test_clahe_raises_local_contrast_of_rgb_and_mono() -> None:
    image = _murky()
    out = ClaheEnhancer().enhance(image)
    assert out.shape == image.shape and out.dtype == np.uint8
    gray_in = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(float)
    gray_out = cv2.cvtColor(out, cv2.COLOR_RGB2GRAY).astype(float)
    assert gray_out.std() > 1.5 * gray_in.std()
    mono = ClaheEnhancer().enhance(image[..., 1])
    assert mono.shape == image.shape[:2] and mono.std() > 1.5 * image[..., 1].std()


def test_grayworld_balances_channel_means() -> None:
    image = _murky()
    means_in = image.reshape(-1, 3).mean(axis=0)
    means_out = GrayWorldEnhancer().enhance(image).reshape(-1, 3).mean(axis=0)
    assert np.ptp(means_in) > 40
    assert np.ptp(means_out) < 3
    mono = image[..., 0]
    assert GrayWorldEnhancer().enhance(mono) is mono


def test_blur_lowers_the_noise_and_keeps_the_shape() -> None:
    image = _murky()
    out = make_enhancer(EnhanceConfig(method="blur")).enhance(image)
    assert out.shape == image.shape and out.dtype == np.uint8
    assert np.all(estimate_noise_std(out) < 0.5 * estimate_noise_std(image))
    assert make_enhancer(EnhanceConfig(method="blur")).describe()["sigma"] == "1.0"
    with pytest.raises(RecipeError, match="blur_sigma must be > 0"):
        EnhanceConfig(method="blur", blur_sigma=0.0)


def test_enhance_frames_keeps_every_other_field() -> None:
    frames = [Frame(i, 10 + i, 20 + i, "/cam", "camera", _murky(seed=i)) for i in range(3)]
    out = list(enhance_frames(frames, ClaheEnhancer()))
    assert [(f.index, f.stamp_ns, f.log_time_ns, f.topic) for f in out] == [
        (f.index, f.stamp_ns, f.log_time_ns, f.topic) for f in frames
    ]
    assert not np.array_equal(out[0].image, frames[0].image)
    assert np.array_equal(frames[0].image, _murky(seed=0))  # input untouched


def test_random_homography_pair_is_consistent() -> None:
    image = _murky(240, 320)
    rng = np.random.default_rng(3)
    view0, view1, h_1_from_0 = random_homography_pair(image, 128, rng, TrainConfig())
    assert view0.shape == view1.shape == (128, 128, 3)
    # warping view0 by the homography reproduces view1 where view0 has content
    warped = cv2.warpPerspective(view0, h_1_from_0, (128, 128), flags=cv2.INTER_LINEAR)
    valid = cv2.warpPerspective(np.ones((128, 128), np.uint8), h_1_from_0, (128, 128)) > 0
    valid = cv2.erode(valid.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert valid.mean() > 0.5
    diff = np.abs(warped.astype(int) - view1.astype(int))[valid]
    assert np.median(diff) <= 2
    assert not np.allclose(h_1_from_0, np.eye(3), atol=1e-3)
    # seeded: the same generator state gives the same pair
    again = random_homography_pair(image, 128, np.random.default_rng(3), TrainConfig())
    assert np.array_equal(again[1], view1) and np.allclose(again[2], h_1_from_0)


def test_a_few_training_steps_lower_the_loss(front_end: torch.nn.Module) -> None:
    image = _murky(224, 288)
    config = _small_config(lr=3e-4, view_noise=0.0)
    torch.manual_seed(0)
    model = ResidualEnhancer(config.model)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    device = torch.device("cpu")

    def mean_loss() -> float:
        losses = []
        for seed in range(3):
            loss, _ = pair_loss(
                model, front_end, image, 128, np.random.default_rng(seed), config, device
            )
            assert loss is not None
            losses.append(float(loss.detach()))
        return float(np.mean(losses))

    before = mean_loss()
    for step in range(15):
        stats = training_step(
            model, front_end, optimizer, image, 128, np.random.default_rng(step % 3), config, device
        )
        assert stats is not None and stats["num_pos"] > 0
    after = mean_loss()
    assert after < 0.9 * before, (before, after)


def test_train_writes_a_checkpoint_and_resume_continues_exactly(
    tmp_path: Path, front_end: torch.nn.Module
) -> None:
    images = [_murky(160, 200, seed=s) for s in range(4)]
    two = _small_config(epochs=2)
    straight = train_enhancer_on_images(
        images, two, tmp_path / "straight.pt", quiet=True, front_end=front_end
    )
    ckpt = load_checkpoint(straight)
    assert (ckpt.epoch, ckpt.step, len(ckpt.loss_history)) == (2, 6, 2)
    assert ckpt.train_config["lr"] == two.lr and ckpt.data.frame_count == 4
    assert ckpt.seed == two.seed and ckpt.optimizer_state is not None

    # one epoch, then "resume" to two: the same weights as two epochs straight
    resumed = tmp_path / "resumed.pt"
    train_enhancer_on_images(
        images, _small_config(epochs=1), resumed, quiet=True, front_end=front_end
    )
    assert load_checkpoint(resumed).epoch == 1
    train_enhancer_on_images(images, two, resumed, quiet=True, front_end=front_end)
    again = load_checkpoint(resumed)
    assert again.epoch == 2 and again.step == 6
    for key, value in ckpt.state_dict.items():
        assert torch.allclose(again.state_dict[key], value, atol=1e-6), key

    # finished work is skipped; another configuration is refused with a hint
    mtime = straight.stat().st_mtime_ns
    train_enhancer_on_images(images, two, straight, quiet=True, front_end=front_end)
    assert straight.stat().st_mtime_ns == mtime
    with pytest.raises(EnhanceError) as excinfo:
        train_enhancer_on_images(
            images, _small_config(epochs=2, lr=5e-4), straight, quiet=True, front_end=front_end
        )
    assert "lr" in excinfo.value.one_line() and "--no-resume" in excinfo.value.one_line()
    with pytest.raises(EnhanceError, match="other data"):
        train_enhancer_on_images(images[:3], two, straight, quiet=True, front_end=front_end)

    learned = LearnedEnhancer(straight, device="cpu")
    out = learned.enhance(images[0])
    assert out.shape == images[0].shape and out.dtype == np.uint8
    assert learned.describe()["epoch"] == "2"
    assert learned.describe()["inference_epoch"] == "2"  # not validated: the last epoch


def test_training_rejects_tiny_frames(tmp_path: Path) -> None:
    with pytest.raises(EnhanceError, match="too small"):
        train_enhancer_on_images([_murky(40, 50)], _small_config(), tmp_path / "x.pt", quiet=True)
    with pytest.raises(EnhanceError):
        TrainConfig(crop=100)


def test_detection_term_is_optional_and_carries_gradients(front_end: torch.nn.Module) -> None:
    image = _murky(224, 288)
    device = torch.device("cpu")
    torch.manual_seed(0)
    model = ResidualEnhancer(EnhancerConfig(channels=16, downscale=4))
    with torch.no_grad():
        model.tail.weight.normal_(0, 0.01)
    plain, stats = pair_loss(
        model,
        front_end,
        image,
        128,
        np.random.default_rng(1),
        _small_config(view_noise=0.0),
        device,
    )
    assert plain is not None and "detection" not in stats
    config = _small_config(view_noise=0.0, detection_weight=0.5)
    loss, stats = pair_loss(model, front_end, image, 128, np.random.default_rng(1), config, device)
    assert loss is not None and stats["detection"] > 0
    assert loss.item() == pytest.approx(plain.item() + 0.5 * stats["detection"], rel=1e-5)
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())


def test_the_detector_sees_the_clamped_image_inference_writes(front_end: torch.nn.Module) -> None:
    image = _murky(224, 288)
    model = ResidualEnhancer(EnhancerConfig(channels=16, downscale=4))
    with torch.no_grad():  # an offset of -0.5 everywhere: most pixels leave [0, 1]
        model.tail.bias[9:12] = -0.5 / model.config.residual_scale
    seen: list[torch.Tensor] = []

    def recording_front_end(images: torch.Tensor) -> object:
        seen.append(images.detach())
        return front_end(images)

    recording_front_end.log_assignment = front_end.log_assignment  # type: ignore[attr-defined]
    config = _small_config(view_noise=0.0, clamp=True)
    pair_loss(
        model,
        recording_front_end,
        image,
        128,
        np.random.default_rng(0),
        config,
        torch.device("cpu"),
    )
    with torch.no_grad():
        unclamped = model(torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255.0)
    assert float(unclamped.min()) < -0.3  # the model does push pixels out of range
    assert len(seen) == 1 and float(seen[0].min()) >= 0.0 and float(seen[0].max()) <= 1.0
    assert int(enhance_array(model, image).min()) == 0  # and inference writes them black


def test_the_noise_estimate_recovers_white_noise() -> None:
    image = _murky(240, 320)  # noise of std 0.015 added after the blur
    estimate = estimate_noise_std(image)
    assert estimate.shape == (3,)
    assert np.all(np.abs(estimate - 0.015) < 0.004)
    smooth = cv2.GaussianBlur(image, (0, 0), 2.0)
    assert np.all(estimate_noise_std(smooth) < 0.004)
    assert estimate_noise_std(image[..., 1]).shape == (1,)


def _views_misfit(front_end: torch.nn.Module, config: TrainConfig) -> float:
    """Median |view1 - view0 warped by the true homography| of one pair the detector sees."""
    image = _murky(224, 288)
    model = ResidualEnhancer(EnhancerConfig(channels=16, downscale=4))  # the identity at init
    seen: list[torch.Tensor] = []

    def recording_front_end(images: torch.Tensor) -> object:
        seen.append(images.detach())
        return front_end(images)

    recording_front_end.log_assignment = front_end.log_assignment  # type: ignore[attr-defined]
    source, noise_std = training_source(image, config)
    rng = np.random.default_rng(5)
    pair_loss(model, recording_front_end, source, 128, rng, config, torch.device("cpu"), noise_std)
    view0, view1 = (v.permute(1, 2, 0).numpy() for v in seen[0])
    _, _, h_1_from_0 = random_homography_pair(source, 128, np.random.default_rng(5), config)
    warped = cv2.warpPerspective(view0, h_1_from_0, (128, 128), flags=cv2.INTER_LINEAR)
    valid = cv2.warpPerspective(np.ones((128, 128), np.uint8), h_1_from_0, (128, 128)) > 0
    valid = cv2.erode(valid.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    return float(np.median(np.abs(warped - view1)[valid]))


def test_resampled_noise_gives_each_view_its_own(front_end: torch.nn.Module) -> None:
    shared = _views_misfit(front_end, _small_config(resample_noise=False))
    own = _views_misfit(front_end, _small_config(resample_noise=True))
    # two draws of std 0.015 differ by |N(0, 0.021)|, median ~0.014; a shared draw only by
    # the interpolation of the warp
    assert own > 0.01 and own > 2 * shared
    source, noise_std = training_source(_murky(224, 288), _small_config(resample_noise=True))
    assert np.all(estimate_noise_std(source) < 0.5 * noise_std)
    with pytest.raises(EnhanceError, match="resample_blur"):
        TrainConfig(resample_blur=0.0)


def test_validation_keeps_the_identity_when_training_made_it_worse(tmp_path: Path) -> None:
    images = [_murky(160, 224, seed=s) for s in range(3)]
    config = _small_config(validation_pairs=2)
    data = DataIdentity(
        (RecordingIdentity("a", "0" * 64, 2), RecordingIdentity("b", "1" * 64, 1)), 3
    )
    selection = _EpochSelection(images, data, config, torch.device("cpu"))
    # one real pair: frames 0-1 of "a" ("a"-"b" spans two recordings), and two view pairs
    assert len(selection.pairs.real_pairs) == 1 and len(selection.pairs.view_pairs) == 2
    model = ResidualEnhancer(config.model)
    identity = {k: v.clone() for k, v in model.state_dict().items()}
    selection.score(model, 0)
    with torch.no_grad():  # "training" that blackens the images
        model.tail.bias[9:12] = -1.0 / model.config.residual_scale
    selection.score(model, 1)
    first, second = selection.scored
    assert first["relative"] == 1.0 and first["real_inliers"] > 0 and first["view_correct"] > 0
    assert second["relative"] < 0.5
    assert selection.best_epoch == 0
    best = selection.best_weights(1)
    assert best is not None and all(torch.equal(best[k], identity[k]) for k in identity)

    save_checkpoint(
        tmp_path / "e.pt",
        Checkpoint(
            model_config=config.model,
            state_dict=model.state_dict(),
            epoch=1,
            validation=selection.scored,
            best_epoch=selection.best_epoch,
            best_state_dict=best,
        ),
    )
    learned = LearnedEnhancer(tmp_path / "e.pt", device="cpu")
    assert learned.checkpoint.inference_epoch == 0
    assert np.array_equal(learned.enhance(images[0]), images[0])  # the identity, not black


def test_training_validates_every_epoch_and_resume_keeps_the_record(
    tmp_path: Path, front_end: torch.nn.Module
) -> None:
    images = [_murky(160, 224, seed=s) for s in range(3)]
    two = _small_config(epochs=2, validation_pairs=2, select_initial_filter=False)
    straight = load_checkpoint(
        train_enhancer_on_images(images, two, tmp_path / "s.pt", quiet=True, front_end=front_end)
    )
    assert [row["epoch"] for row in straight.validation] == [0.0, 1.0, 2.0]
    assert straight.validation[0]["relative"] == 1.0
    best = max(straight.validation, key=lambda row: row["relative"])
    assert straight.best_epoch == int(best["epoch"])
    assert (straight.best_state_dict is None) == (straight.best_epoch == 2)

    resumed = tmp_path / "r.pt"
    train_enhancer_on_images(
        images, dataclasses.replace(two, epochs=1), resumed, quiet=True, front_end=front_end
    )
    again = load_checkpoint(
        train_enhancer_on_images(images, two, resumed, quiet=True, front_end=front_end)
    )
    assert again.validation == straight.validation and again.best_epoch == straight.best_epoch


def test_training_starts_from_the_blur_that_validates_best_on_noisy_frames(
    tmp_path: Path, front_end: torch.nn.Module
) -> None:
    rng = np.random.default_rng(3)
    images = [  # much noisier than the murky frames: a blur must match better
        np.clip(_murky(160, 224, seed=s) + rng.normal(0, 14, (160, 224, 3)), 0, 255).astype(
            np.uint8
        )
        for s in range(3)
    ]
    config = _small_config(epochs=0, validation_pairs=2, model=EnhancerConfig(channels=8))
    checkpoint = load_checkpoint(
        train_enhancer_on_images(images, config, tmp_path / "e.pt", quiet=True, front_end=front_end)
    )
    sigmas = config.model.smoothing_sigmas
    rows = checkpoint.validation
    assert [row["initial_sigma"] for row in rows] == [0.0, *sigmas]  # the identity first
    assert rows[0]["relative"] == 1.0
    best = max(rows, key=lambda row: row["relative"])
    assert best["relative"] > 1.0 and checkpoint.initial_sigma == best["initial_sigma"] > 0
    assert checkpoint.inference_epoch == 0
    # the model written is that blur
    learned = LearnedEnhancer(tmp_path / "e.pt", device="cpu").enhance(images[0])
    blurred = gaussian_blur(
        torch.from_numpy(images[0]).permute(2, 0, 1)[None].float() / 255.0, best["initial_sigma"]
    )
    expected = (blurred[0].permute(1, 2, 0) * 255.0 + 0.5).to(torch.uint8).numpy()
    assert np.abs(learned.astype(int) - expected).max() <= 1

    without = _small_config(epochs=0, validation_pairs=2, select_initial_filter=False)
    plain = load_checkpoint(
        train_enhancer_on_images(
            images, without, tmp_path / "i.pt", quiet=True, front_end=front_end
        )
    )
    assert len(plain.validation) == 1 and plain.initial_sigma == 0.0
    identity = LearnedEnhancer(tmp_path / "i.pt", device="cpu").enhance(images[0])
    assert np.array_equal(identity, images[0])
