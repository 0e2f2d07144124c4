"""Encoders: shapes, weights handling, preprocessing, unfrozen gradients, bf16 tolerance."""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest
import torch

from akgvp.constants import CATEGORIES
from akgvp.encoders import create_encoder
from akgvp.encoders.clip import category_phrase
from akgvp.encoders.store import BF16_TOLERANCE
from akgvp.errors import InputError

torch.set_num_threads(1)


def frames(n: int, size: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def clip_tiny():
    return create_encoder("clip-rn50", "random-init", "tiny")


@pytest.fixture(scope="module")
def imagenet_tiny():
    return create_encoder("imagenet-rn50", "random-init", "tiny")


def test_tiny_shapes_and_tags(clip_tiny, imagenet_tiny):
    f = clip_tiny.encode_images(frames(3, 64))
    assert f.shape == (3, 512, 2, 2) and clip_tiny.image_shape == (512, 2, 2)
    assert clip_tiny.tag == "clip-rn50-tiny@random-init" and clip_tiny.weights_stamp == "random-init"
    obj = clip_tiny.encode_categories(CATEGORIES)
    assert obj.shape == (22, 1024)
    torch.testing.assert_close(obj.norm(dim=1), torch.ones(22))
    assert not torch.allclose(obj[0], obj[1])
    g = imagenet_tiny.encode_images(frames(2, 64))
    assert g.shape == (2, 2048, 2, 2) and imagenet_tiny.tag == "imagenet-rn50-tiny@random-init"
    torch.testing.assert_close(imagenet_tiny.encode_categories(["Book", "AlarmClock"]), torch.eye(22)[[1, 0]])


@pytest.mark.parametrize("name", ["clip-rn50", "imagenet-rn50"])
def test_full_scale_is_rn50_7x7(name):
    enc = create_encoder(name, "random-init", "full")
    assert enc.encode_images(frames(1, 224)).shape == (1, 2048, 7, 7)
    assert enc.tag == f"{name}@random-init"
    assert enc.encode_categories(["Fridge"]).shape == (1, 1024 if name == "clip-rn50" else 22)


def test_random_init_is_reproducible(clip_tiny):
    again = create_encoder("clip-rn50", "random-init", "tiny")
    x = frames(2, 64)
    torch.testing.assert_close(again.encode_images(x), clip_tiny.encode_images(x), rtol=0, atol=0)


def test_preprocessing_matches_open_clip_eval_transform(clip_tiny):
    import open_clip
    from PIL import Image

    x = frames(2, 64, seed=3)
    ref = open_clip.image_transform(64, is_train=False, mean=open_clip.OPENAI_DATASET_MEAN, std=open_clip.OPENAI_DATASET_STD)
    want = torch.stack([ref(Image.fromarray(f)) for f in x])
    torch.testing.assert_close(clip_tiny.trunk.preprocess(torch.from_numpy(x)), want, rtol=0, atol=1e-5)
    up = clip_tiny.trunk.preprocess(torch.from_numpy(frames(1, 16)))  # resized to the input size
    assert up.shape == (1, 3, 64, 64)


def test_category_phrases():
    assert category_phrase("CoffeeMachine") == "coffee machine"
    assert category_phrase("Television") == "television"


def test_missing_weight_file_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="missing") as e:
        create_encoder("clip-rn50", str(tmp_path / "nope.pt"), "tiny")
    assert "nope.pt" in str(e.value) and "--weights" in str(e.value)
    with pytest.raises(InputError, match="IMAGENET1K_V2"):
        create_encoder("imagenet-rn50", str(tmp_path / "nope.pth"), "full")
    with pytest.raises(InputError, match="encoder"):
        create_encoder("vit-b32", "random-init")


def test_openai_offline_says_how_to_supply_a_file():
    with pytest.raises(InputError, match="open_clip_pytorch_model.bin"):
        create_encoder("clip-rn50", "openai", "full")


def _reference_net(name: str):
    """A tiny net with non-default weights, and its f_img reference (trunk without pooling)."""
    import open_clip
    from torchvision.models.resnet import Bottleneck, ResNet

    from akgvp.encoders.clip import _register_tiny_config

    _register_tiny_config()
    with torch.random.fork_rng():
        torch.manual_seed(7)
        if name == "clip-rn50":
            net = open_clip.create_model("RN50-akgvp-tiny").eval()
            v = net.visual
            return net, lambda x: v.layer4(v.layer3(v.layer2(v.layer1(v.stem(x)))))
        net = ResNet(Bottleneck, [1, 1, 1, 1], width_per_group=16).eval()
        return net, torch.nn.Sequential(*list(net.children())[:-2])


@pytest.mark.parametrize("name", ["clip-rn50", "imagenet-rn50"])
def test_local_weights_file_roundtrip(tmp_path, name):
    net, reference = _reference_net(name)
    path = tmp_path / "weights.pt"
    torch.save(net.state_dict(), path)
    loaded = create_encoder(name, str(path), "tiny")
    assert loaded.weights_stamp.startswith("file:") and len(loaded.weights_stamp) == 17
    assert loaded.tag == f"{name}-tiny@{loaded.weights_stamp.replace(':', '-')}"
    x = torch.from_numpy(frames(2, 64, seed=5))
    with torch.no_grad():
        want = reference(loaded.trunk.preprocess(x))
    torch.testing.assert_close(loaded.encode_images(x), want)
    random = create_encoder(name, "random-init", "tiny").encode_images(x)
    assert not torch.allclose(random, want)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="bad.pt"):
        create_encoder(name, str(tmp_path / "bad.pt"), "tiny")


def test_clip_text_features_come_from_the_loaded_text_tower(tmp_path):
    import open_clip

    net, _ = _reference_net("clip-rn50")
    torch.save(net.state_dict(), tmp_path / "w.pt")
    loaded = create_encoder("clip-rn50", str(tmp_path / "w.pt"), "tiny")
    with torch.no_grad():
        want = net.encode_text(open_clip.tokenize(["a photo of a coffee machine."]), normalize=True)
    torch.testing.assert_close(loaded.encode_categories(["CoffeeMachine"]), want)


def test_unfrozen_trunk_gets_gradients_and_keeps_bn_statistics():
    enc = create_encoder("clip-rn50", "random-init", "tiny")
    trunk = enc.unfreeze()
    bn = enc.trunk.body.bn1
    before = bn.running_mean.clone()
    out = trunk(torch.from_numpy(frames(4, 64)))
    out.square().sum().backward()
    grads = [p.grad for p in trunk.parameters()]
    assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0
    assert not bn.training and torch.equal(bn.running_mean, before)


def test_bf16_within_tolerance_of_fp32(clip_tiny):
    x = frames(4, 64, seed=9)
    a, b = clip_tiny.encode_images(x, "fp32"), clip_tiny.encode_images(x, "bf16")
    assert float((b - a).norm() / a.norm()) <= BF16_TOLERANCE
