"""The residual enhancer network and its checkpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from logproc.errors import EnhanceError
from logproc.models.enhancer import (
    Checkpoint,
    DataIdentity,
    EnhancerConfig,
    RecordingIdentity,
    ResidualEnhancer,
    enhance_array,
    gaussian_blur,
    load_checkpoint,
    load_enhancer,
    save_checkpoint,
)
from logproc.provenance import content_digest


def _perturbed(config: EnhancerConfig, seed: int = 1) -> ResidualEnhancer:
    torch.manual_seed(seed)
    model = ResidualEnhancer(config)
    with torch.no_grad():
        model.tail.weight.normal_(0, 0.01)
    return model


@pytest.mark.parametrize("output", ["affine", "filter"])
@pytest.mark.parametrize("downscale", [1, 2, 4])
@pytest.mark.parametrize("size", [(37, 51), (64, 96)])
def test_fresh_model_is_identity_on_any_size(
    downscale: int, size: tuple[int, int], output: str
) -> None:
    model = ResidualEnhancer(EnhancerConfig(channels=8, downscale=downscale, output=output))
    x = torch.rand(2, 3, *size)
    y = model(x)
    assert y.shape == x.shape
    assert torch.equal(y, x)  # zero-initialised tail: I = I' at the start of training


def test_architecture_is_the_papers() -> None:
    model = ResidualEnhancer()
    assert len(model.blocks) == 3
    assert model.head.out_channels == 64
    assert all(block.conv1.out_channels == 64 for block in model.blocks)  # type: ignore[union-attr]


def test_residual_changes_images_and_is_fully_convolutional() -> None:
    model = _perturbed(EnhancerConfig(channels=8, downscale=2)).eval()
    x = torch.rand(1, 3, 128, 128)
    y = model(x)
    assert not torch.allclose(y, x)
    # the output of a crop equals the crop of the output beyond the receptive field (16 px)
    inner = model(x[..., 32:96, 32:96])
    assert torch.allclose(inner[..., 24:40, 24:40], y[..., 56:72, 56:72], atol=1e-5)


def test_enhance_array_keeps_shape_and_mono(murky_image: np.ndarray) -> None:
    model = _perturbed(EnhancerConfig(channels=8))
    out = enhance_array(model, murky_image)
    assert out.shape == murky_image.shape and out.dtype == np.uint8
    mono = enhance_array(model, murky_image[..., 1])
    assert mono.shape == murky_image.shape[:2]
    identity = enhance_array(ResidualEnhancer(EnhancerConfig(channels=8)), murky_image)
    assert np.array_equal(identity, murky_image)


def test_the_filter_output_can_smooth_and_sharpen_but_not_add_texture() -> None:
    config = EnhancerConfig(channels=8, output="filter", smoothing_sigmas=(1.0, 2.0))
    model = ResidualEnhancer(config)
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():  # a weight of 1 on the first smoothed copy everywhere: its blur
        model.tail.bias[12] = 1.0 / config.residual_scale
    inner = (..., slice(8, -8), slice(8, -8))  # away from the padded borders
    assert torch.allclose(model(x)[inner], gaussian_blur(x, 1.0)[inner], atol=1e-5)
    assert float(model(x).detach().std()) < 0.6 * float(x.std())  # white noise smoothed
    with torch.no_grad():  # a negative weight: unsharp masking
        model.tail.bias[12] = -1.0 / config.residual_scale
    assert float(model(x).detach().std()) > 1.2 * float(x.std())
    flat = torch.full((1, 3, 64, 96), 0.4)
    assert torch.allclose(model(flat), flat, atol=1e-6)  # nothing printed on a flat image
    with pytest.raises(EnhanceError, match="smoothing sigmas"):
        EnhancerConfig(output="filter", smoothing_sigmas=())


def test_uniform_smoothing_is_the_identity_or_a_blur_whatever_the_tail_held() -> None:
    config = EnhancerConfig(channels=8, output="filter", smoothing_sigmas=(1.0, 2.0))
    model = ResidualEnhancer(config)
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():  # a trained tail: the uniform filter must replace it, not add to it
        for param in model.tail.parameters():
            param.normal_(0.0, 0.1)
    model.smooth_uniformly((0.0, 1.0))
    inner = (..., slice(8, -8), slice(8, -8))
    assert torch.allclose(model(x)[inner], gaussian_blur(x, 2.0)[inner], atol=1e-5)
    model.smooth_uniformly((0.0, 0.0))
    assert torch.allclose(model(x), x, atol=1e-6)
    with pytest.raises(EnhanceError, match="2 weights"):
        model.smooth_uniformly((1.0,))
    with pytest.raises(EnhanceError, match="filter output"):
        ResidualEnhancer(EnhancerConfig(channels=8, output="affine")).smooth_uniformly(
            (1.0, 0.0, 0.0)
        )


def test_rejects_wrong_channel_count() -> None:
    with pytest.raises(EnhanceError):
        ResidualEnhancer()(torch.rand(1, 1, 16, 16))
    with pytest.raises(EnhanceError):
        EnhancerConfig(downscale=0)


def test_checkpoint_round_trip(tmp_path: Path) -> None:
    config = EnhancerConfig(channels=8, downscale=2)
    model = _perturbed(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.rand(1, 3, 32, 32)).mean().backward()
    optimizer.step()
    data = DataIdentity((RecordingIdentity("a.mcap", "ab" * 32, 12),), 12)
    path = save_checkpoint(
        tmp_path / "enh.pt",
        Checkpoint(
            model_config=config,
            state_dict=model.state_dict(),
            train_config={"epochs": 3, "lr": 1e-3},
            data=data,
            seed=7,
            epoch=2,
            step=40,
            optimizer_state=optimizer.state_dict(),
            loss_history=[1.5, 1.2],
        ),
    )
    assert [p.name for p in tmp_path.iterdir()] == ["enh.pt"]  # no temp file left
    loaded = load_checkpoint(path)
    assert loaded.model_config == config
    assert loaded.data == data and loaded.data.same_content(data)
    assert (loaded.seed, loaded.epoch, loaded.step) == (7, 2, 40)
    assert loaded.loss_history == [1.5, 1.2]
    assert loaded.train_config == {"epochs": 3, "lr": 1e-3}
    assert set(loaded.versions) >= {"logproc", "torch", "kornia"}
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict[key], value)
    # the optimizer state restores (Adam moments) for resume
    again = torch.optim.Adam(model.parameters(), lr=1e-3)
    assert loaded.optimizer_state is not None
    again.load_state_dict(loaded.optimizer_state)
    assert again.state_dict()["state"][0]["step"] == optimizer.state_dict()["state"][0]["step"]
    x = torch.rand(1, 3, 40, 40)
    assert torch.allclose(load_enhancer(path, "cpu")(x), model(x))


def test_bad_checkpoints_raise_enhance_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(EnhanceError) as excinfo:
        load_checkpoint(junk)
    assert (
        "junk.pt" in excinfo.value.one_line()
        and "logproc enhancer train" in excinfo.value.one_line()
    )
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(EnhanceError, match="not a logproc enhancer"):
        load_checkpoint(other)
    with pytest.raises(EnhanceError, match="no such"):
        load_checkpoint(tmp_path / "missing.pt")


def test_content_hash_of_files_and_folders(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "a.db3").write_bytes(b"123")
    (tmp_path / "bag" / "metadata.yaml").write_bytes(b"x: 1")
    first = content_digest(tmp_path / "bag")
    assert first == content_digest(tmp_path / "bag")
    (tmp_path / "bag" / "a.db3").write_bytes(b"124")
    assert content_digest(tmp_path / "bag") != first
    (tmp_path / "f.bin").write_bytes(b"abc")
    assert content_digest(tmp_path / "f.bin") == (
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    )
