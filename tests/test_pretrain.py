"""In-world perception (akgvp.pretrain): corpus disjointness, the three tiny pre-trainings, the
learned detector in the observation builder, and the errors of missing / corrupt inputs."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from akgvp.cli import main
from akgvp.constants import CATEGORIES
from akgvp.errors import InputError
from akgvp.paths import world_paths
from akgvp.pretrain.corpus import (
    build_corpus,
    corpus_dir,
    corpus_scene_names,
    detector_corpus_dir,
    load_corpus,
)
from akgvp.pretrain.loop import LoopConfig
from akgvp.profiles import PROFILES, get_profile

CFG = dict(steps=8, batch=32, lr=2e-3, warmup=1, threads=1)


#: Side of the tiny tests' detector frames: not the tiny scenes' 64 px, so they are rendered.
DET_SIZE = 96
DET_SPEC = dict(input_size=DET_SIZE, stem="patch", head="fpn")


@pytest.fixture(scope="module")
def tiny_corpus_base(tmp_path_factory):
    base = tmp_path_factory.mktemp("corpus") / "synthetic" / "tiny"
    build_corpus(base, "tiny", 64, seed=0, per_type=1)
    build_corpus(base, "tiny", DET_SIZE, seed=0, per_type=2, detector=True)  # one held-out scene a type
    return base


@pytest.fixture(scope="module")
def tiny_corpus(tiny_corpus_base):
    return load_corpus(corpus_dir(tiny_corpus_base, 64))


@pytest.fixture(scope="module")
def tiny_det_corpus(tiny_corpus_base):
    return load_corpus(detector_corpus_dir(tiny_corpus_base, DET_SIZE))


def test_corpus_scenes_are_no_navigation_scene(tiny_corpus, tiny_world_root):
    nav = {s for p in PROFILES.values() for s in p.all_scenes()}
    for p in PROFILES:
        assert not set(corpus_scene_names(p)) & nav
    assert not set(tiny_corpus.manifest["scenes"]) & nav
    # and no corpus scene is a navigation scene under another name: it would repeat its frames
    # (a few close-ups of a bare wall or a television can coincide across rooms, nothing more)
    from akgvp.scenes.world import World

    world = World.open(world_paths("synthetic", "tiny", tiny_world_root).scenes, get_profile("tiny").all_scenes())
    nav_frames = {f.tobytes() for s in world.scenes for f in np.asarray(s.frames)}
    for i, name in enumerate(tiny_corpus.manifest["scenes"]):
        frames = tiny_corpus.frames[tiny_corpus.scene == i]
        shared = np.mean([f.tobytes() in nav_frames for f in frames])
        assert len(frames) > 50 and shared < 0.1, (name, shared)


def test_corpus_labels(tiny_corpus):
    c = tiny_corpus
    assert c.frames.shape[1:] == (64, 64, 3) and c.frames.dtype == np.uint8
    assert c.in_view.shape == c.near.shape == (c.n, len(CATEGORIES)) and c.boxes.shape == (c.n, len(CATEGORIES), 4)
    boxes = c.boxes[c.in_view]
    assert np.isfinite(boxes).all() and (boxes[:, :2] < boxes[:, 2:]).all() and boxes.min() >= 0 and boxes.max() <= 1
    assert np.isnan(c.boxes[c.area == 0]).all()
    assert c.in_view.sum() > c.near.sum() * 0.8  # any-distance labels: at least about as many as within 1.5 m
    assert set(np.unique(c.room)) == {0, 1, 2, 3}


def test_pretrain_clip_lowers_loss_and_reloads_identically(tiny_corpus, tmp_path):
    from akgvp.encoders import create_encoder
    from akgvp.pretrain.clip import train_clip

    out = tmp_path / "clip.pt"
    meta = train_clip(tiny_corpus, out, "tiny", LoopConfig(**CFG), progress=False)
    assert meta["train_loss_last"] < meta["train_loss_first"]
    a = create_encoder("clip-rn50", str(out), "tiny")
    b = create_encoder("clip-rn50", str(out), "tiny")
    r = create_encoder("clip-rn50", "random-init", "tiny")
    frames = tiny_corpus.frames[:8]
    fa, fb, fr = a.encode_images(frames), b.encode_images(frames), r.encode_images(frames)
    assert torch.equal(fa, fb) and not torch.allclose(fa, fr)
    assert torch.equal(a.encode_categories(), b.encode_categories())
    assert a.weights_stamp.startswith("inworld:tiny-64px:s8:") and "openai" not in a.tag
    assert a.tag.startswith("clip-rn50-tiny@inworld-tiny-64px-s8-")


def test_inworld_alias_names_a_stable_folder_and_checks_its_file(tiny_corpus, tmp_path):
    """``--weights inworld``: the file ``akgvp pretrain`` wrote for this world and profile, in a
    folder ``<encoder>@inworld`` that does not change with the file; the stamp (sha) does."""
    import json
    import shutil

    from akgvp.encoders import create_encoder, encoder_tag
    from akgvp.encoders.base import pretrained_file
    from akgvp.pretrain.clip import train_clip

    pdir = tmp_path / "pretrained"
    with pytest.raises(InputError, match="clip-rn50-tiny.pt"):
        create_encoder("clip-rn50", "inworld", "tiny", pdir)
    out = pretrained_file(pdir, "clip-rn50", "tiny")
    train_clip(tiny_corpus, out, "tiny", LoopConfig(**CFG), progress=False)
    enc = create_encoder("clip-rn50", "inworld", "tiny", pdir)
    assert enc.tag == encoder_tag("clip-rn50", "inworld", "tiny") == "clip-rn50-tiny@inworld"
    assert enc.weights_stamp.startswith("inworld:tiny-64px:s8:")
    with pytest.raises(InputError, match="data folder"):
        create_encoder("clip-rn50", "inworld", "tiny")  # no world to read it from
    side = out.with_name(out.name + ".stamp.json")
    meta = json.loads(side.read_text())
    side.write_text(json.dumps({**meta, "sha256": "0" * 64}))  # the sidecar of another file
    with pytest.raises(InputError, match="stamp.json"):
        create_encoder("clip-rn50", "inworld", "tiny", pdir)
    shutil.copy(out, tmp_path / "copy.pt")  # an explicit file keeps its own stamped folder
    assert create_encoder("clip-rn50", str(tmp_path / "copy.pt"), "tiny").tag.startswith("clip-rn50-tiny@file-")


def test_stable_folders_refuse_stale_contents(tiny_corpus, tiny_detector, tmp_path):
    """A store in ``@inworld`` built from an older in-world file, or graphs in ``+det-learned``
    from another detector (or other features), are refused by the run, naming the manifest."""
    import json

    from akgvp.encoders.base import pretrained_file
    from akgvp.pretrain.clip import train_clip
    from akgvp.pretrain.detector import LearnedDetector
    from akgvp.rl.config import RunConfig
    from akgvp.rl.context import check_artifact_stamps, graph_tag, run_paths

    cfg = RunConfig.model_validate({"profile": "tiny", "data_root": str(tmp_path), "detector": "learned",
                                    "encoder": {"name": "clip-rn50", "weights": "inworld"}})
    assert graph_tag(cfg) == "clip-rn50-tiny@inworld+det-learned"
    paths = run_paths(cfg)
    out = pretrained_file(paths.pretrained, "clip-rn50", "tiny")
    train_clip(tiny_corpus, out, "tiny", LoopConfig(**CFG), progress=False)
    stamp = json.loads(out.with_name(out.name + ".stamp.json").read_text())["stamp"]
    det = LearnedDetector(tiny_detector[0])
    gdir = paths.graphs(graph_tag(cfg))
    (gdir / "continuous").mkdir(parents=True)
    manifest = gdir / "continuous" / "manifest.json"
    manifest.write_text(json.dumps({"weights_stamp": stamp, "detector": det.stamp}))
    check_artifact_stamps(cfg, SimpleNamespace(weights_stamp=stamp, path=tmp_path), gdir, det)  # all current
    with pytest.raises(InputError, match="weights_stamp"):
        check_artifact_stamps(cfg, SimpleNamespace(weights_stamp="inworld:older", path=tmp_path), gdir, det)
    manifest.write_text(json.dumps({"weights_stamp": stamp, "detector": "learned detector x, 1 steps, sha 000000000000"}))
    with pytest.raises(InputError, match="manifest.json"):
        check_artifact_stamps(cfg, SimpleNamespace(weights_stamp=stamp, path=tmp_path), gdir, det)
    manifest.write_text(json.dumps({"weights_stamp": "random-init", "detector": det.stamp}))
    with pytest.raises(InputError, match="weights_stamp"):
        check_artifact_stamps(cfg, SimpleNamespace(weights_stamp=stamp, path=tmp_path), gdir, det)


def test_pretrain_imagenet_loads_through_weights(tiny_corpus, tmp_path):
    from akgvp.encoders import create_encoder
    from akgvp.pretrain.imagenet import train_imagenet

    out = tmp_path / "imagenet.pt"
    meta = train_imagenet(tiny_corpus, out, "tiny", LoopConfig(**CFG), progress=False)
    assert meta["train_loss_last"] < meta["train_loss_first"]
    enc = create_encoder("imagenet-rn50", str(out), "tiny")
    r = create_encoder("imagenet-rn50", "random-init", "tiny")
    assert enc.weights_stamp.startswith("inworld:")
    assert not torch.allclose(enc.encode_images(tiny_corpus.frames[:4]), r.encode_images(tiny_corpus.frames[:4]))


@pytest.fixture(scope="module")
def tiny_detector(tiny_det_corpus, tmp_path_factory):
    """An FPN detector (patch stem, random start) on frames rendered at 96 px (not the tiny scenes'
    64, so the detections render them)."""
    from akgvp.pretrain.detector import DetectorSpec, train_detector

    out = tmp_path_factory.mktemp("det") / "detector.pt"
    meta = train_detector(tiny_det_corpus, out, "tiny", LoopConfig(**CFG), DetectorSpec(**DET_SPEC), progress=False)
    return out, meta


def test_detector_corpus_holds_frames_rendered_at_its_side_and_their_labels(tiny_corpus, tiny_det_corpus, tiny_corpus_base):
    from akgvp.scenes.synthetic.build import layout
    from akgvp.scenes.synthetic.geometry import Geometry
    from akgvp.scenes.synthetic.render import render_position

    d, c = tiny_det_corpus, tiny_corpus
    assert d.frames.shape[1:] == (DET_SIZE, DET_SIZE, 3) and d.name == "tiny-det96px" and c.name == "tiny-64px"
    assert len(d.manifest["scenes"]) == 8 and len(d.split()[1]) > 0  # one scene of each type held out
    assert d.manifest["held_out"] == "cover" and c.manifest["held_out"] == "last"
    name = d.manifest["scenes"][0]
    geom, _, positions, *_ = layout(name, get_profile("tiny"), 0)
    geom = Geometry.from_json(geom.to_json())  # the geometry a scene stores
    rgb, ids, _ = render_position(geom, positions[0], DET_SIZE, with_ids=True)
    np.testing.assert_array_equal(d.frames[:16], rgb)  # rendered at its side, not resized
    i, j = d.scene == 0, c.scene == c.manifest["scenes"].index(name)
    np.testing.assert_array_equal(d.near[i], c.near[j])  # the contract's visibility, whatever the render
    assert np.abs(d.area[i].astype(float) - c.area[j]).max() < 0.02  # areas from its own render's ids
    # deflated on disk (the frames are most of it), and a rerun finds everything current
    per_frame = {k: sum(f.stat().st_size for f in (tiny_corpus_base / "corpus" / k / "scenes").glob("*.npz")) / n
                 for k, n in (("64px", c.n), (f"detector-{DET_SIZE}px", d.n))}
    assert per_frame[f"detector-{DET_SIZE}px"] < per_frame["64px"]  # 2.25x the pixels, stored in less
    status = build_corpus(tiny_corpus_base, "tiny", DET_SIZE, seed=0, per_type=2, detector=True)
    assert set(status.values()) == {"up-to-date"}


def test_scene_frames_render_at_the_detectors_side_unless_stored_at_it(tiny_world_root):
    from akgvp.pretrain.detector import scene_frames
    from akgvp.scenes.synthetic.geometry import Geometry
    from akgvp.scenes.synthetic.render import render_position
    from akgvp.scenes.world import World

    scene = World.open(world_paths("synthetic", "tiny", tiny_world_root).scenes, ["FloorPlan22"]).scenes[0]
    stored = np.concatenate(list(scene_frames(scene, 64, positions=3)))
    np.testing.assert_array_equal(stored, np.asarray(scene.frames))  # the tiny scenes are rendered at 64 px
    big = list(scene_frames(scene, DET_SIZE, positions=3))
    assert sum(len(b) for b in big) == scene.n_states and big[0].shape[1:] == (DET_SIZE, DET_SIZE, 3)
    geom = Geometry.from_json(scene.extra["geometry"])
    np.testing.assert_array_equal(big[-1][-16:], render_position(geom, scene.positions[-1], DET_SIZE))
    foreign = dataclasses.replace(scene, extra={})  # a world without a renderer: its stored frames
    assert next(scene_frames(foreign, DET_SIZE)).shape[1:] == (64, 64, 3)


def test_fpn_detector_and_repeat_factor_sampling(tiny_det_corpus, tmp_path):
    from akgvp.pretrain.detector import DetectorNet, DetectorSpec, repeat_factors

    for spec in (DetectorSpec(**DET_SPEC), DetectorSpec(**DET_SPEC, levels=(1, 2, 3, 4)), DetectorSpec(input_size=DET_SIZE)):
        net = DetectorNet(spec)
        out = net(torch.from_numpy(tiny_det_corpus.frames[:3]))
        assert out.shape == (3, 2 * len(CATEGORIES)) and torch.isfinite(out).all()
    labels = np.zeros((100, 22), bool)
    labels[:50, 0] = True   # common: f = 0.5 >= t
    labels[:1, 1] = True    # rare: f = 0.01 -> sqrt(0.1 / 0.01)
    r = repeat_factors(labels, 0.1)
    assert r[0] == pytest.approx(np.sqrt(10)) and r[1] == 1.0 and r[60] == 1.0
    with pytest.raises(InputError, match="manifest.json"):  # the corpus must be at the detector's side
        from akgvp.pretrain.detector import train_detector

        train_detector(tiny_det_corpus, tmp_path / "d.pt", "tiny", LoopConfig(**CFG), DetectorSpec(input_size=64))


def test_the_covering_split_holds_out_frames_of_every_category():
    """covering_held_out scores k-subsets by sum_c min(positives, enough), ties to the latest
    scenes; a corpus whose manifest says ``cover`` holds those scenes out, ``last`` the last ones."""
    from akgvp.pretrain.corpus import Corpus, covering_held_out

    counts = np.zeros((5, 22), np.int64)
    counts[:, 0] = 50          # a common category in every scene
    counts[1, 1] = 30          # a rare one in scene 1 only
    counts[3, 2] = 10          # another in scene 3 only
    assert covering_held_out(counts, 1) == (1,)
    assert covering_held_out(counts, 2) == (1, 3)
    assert covering_held_out(counts[:, :1], 2) == (3, 4)  # all tie: the last ones
    per_type = 5
    scene = np.repeat(np.arange(per_type * 4), 2).astype(np.int16)  # 4 room types x 5 scenes x 2 frames
    near = np.zeros((len(scene), 22), bool)
    near[:, 0] = True
    near[scene == 1, 1] = True
    names = [f"s{i}" for i in range(per_type * 4)]
    corpus = Corpus(Path("."), {"scenes": names, "held_out_per_type": 1, "held_out": "cover"}, *[None] * 3, near, None, None, scene)
    held = set(scene[corpus.split()[1]].tolist())
    assert held == {1, 9, 14, 19}
    corpus.manifest["held_out"] = "last"
    assert set(scene[corpus.split()[1]].tolist()) == {4, 9, 14, 19}


def test_fbeta_thresholds_trade_recall_for_precision():
    """On a hand-made category the F1 and F0.5 thresholds are the grid points worked out by hand;
    a category without positives keeps the default."""
    from akgvp.pretrain.detector import fbeta_thresholds

    # 10 positives: 6 at 0.9, 4 at 0.3; 10 negatives: 1 at 0.9, 6 at 0.3, 3 at 0.1.
    conf = np.zeros((20, 2), np.float32)
    conf[:, 0] = [0.9] * 6 + [0.3] * 4 + [0.9] * 1 + [0.3] * 6 + [0.1] * 3
    labels = np.zeros((20, 2), bool)
    labels[:10, 0] = True
    # t in (0.1, 0.3]: P 10/17, R 1 -> F1 0.741, F0.5 0.641; t in (0.3, 0.9]: P 6/7, R 0.6 -> F1 0.706, F0.5 0.790
    t1, t05 = fbeta_thresholds(conf, labels, 1.0), fbeta_thresholds(conf, labels, 0.5)
    assert t1[0] == pytest.approx(0.15) and t05[0] == pytest.approx(0.35)
    assert t1[1] == t05[1] == 0.5
    assert fbeta_thresholds(conf, labels, 0.5, default=0.7)[1] == pytest.approx(0.7)


def test_an_imagenet_init_starts_the_trunk_from_the_encoder_file(tiny_corpus, tiny_det_corpus, tiny_detector, tiny_corpus_base,
                                                                 tmp_path, capsys):
    """``init: imagenet``: every stem and stage tensor of the detector's trunk is the in-world
    ImageNet encoder's; a file of another network, or no file, is an InputError."""
    from akgvp.pretrain.checkpoint import load_weights
    from akgvp.pretrain.detector import DetectorNet, DetectorSpec, fit_detector, load_trunk
    from akgvp.pretrain.imagenet import train_imagenet

    enc = tmp_path / "imagenet.pt"
    meta = train_imagenet(tiny_corpus, enc, "tiny", LoopConfig(**CFG), progress=False)
    state, _ = load_weights(enc)
    spec = DetectorSpec(input_size=DET_SIZE, head="fpn", init="imagenet")
    net = DetectorNet(spec)
    assert not torch.equal(net.body.state_dict()["conv1.weight"], state["conv1.weight"])  # seeded, not the file's
    assert meta["stamp"].endswith(load_trunk(net, enc)[:12])  # the file's sha256, for the detector's stamp
    got = net.body.state_dict()
    assert len(got) > 20 and all(torch.equal(v, state[k]) for k, v in got.items())
    with pytest.raises(InputError, match="state_dict"):  # the patch stem is not the encoder's 7x7 conv
        load_trunk(DetectorNet(DetectorSpec(**DET_SPEC, init="imagenet")), enc)
    with pytest.raises(InputError, match="state_dict"):  # a detector file is no ImageNet encoder
        load_trunk(DetectorNet(spec), tiny_detector[0])
    with pytest.raises(InputError, match="init"):
        fit_detector(tiny_det_corpus, spec, LoopConfig(**CFG), tmp_path / "d.pt", "d", progress=False)
    # the profile's detector (init: imagenet) before `akgvp pretrain imagenet`: exit 2 naming the file
    r = ["pretrain", "detector", "--profile", "tiny", "--data-root", str(tiny_corpus_base.parents[1]), "--size", str(DET_SIZE),
         "--steps", "2", "--batch", "8", "--threads", "1", "--out", str(tmp_path / "d.pt")]
    assert main(r) == 2 and "imagenet-rn50-tiny.pt" in capsys.readouterr().err and not (tmp_path / "d.pt").exists()
    assert main([*r, "--init-weights", str(enc)]) == 0
    assert load_weights(tmp_path / "d.pt")[1]["init_sha256"].startswith(meta["stamp"].rsplit(":", 1)[1])


def test_detector_output_shape_and_range(tiny_detector, tiny_world_root, tmp_path):
    from akgvp.pretrain.detector import LearnedDetector
    from akgvp.scenes.world import World

    out, meta = tiny_detector
    assert meta["train_loss_last"] < meta["train_loss_first"]
    det = LearnedDetector(out, tmp_path / "cache")
    world = World.open(world_paths("synthetic", "tiny", tiny_world_root).scenes, ["FloorPlan22"])
    scene = world.scenes[0]
    conf = det.confidences(scene)
    assert conf.shape == (scene.n_states, len(CATEGORIES)) and conf.dtype == np.float32
    assert conf.min() >= 0.0 and conf.max() <= 1.0 and conf.std() > 0
    assert ((det.thresholds > 0) & (det.thresholds < 1)).all()
    hits = det(scene)
    assert hits.dtype == bool and hits.shape == conf.shape
    cached = tmp_path / "cache" / det.tag / f"FloorPlan22-{scene.digest[:12]}.npy"
    assert cached.is_file()
    np.testing.assert_array_equal(det.confidences(scene), conf)  # the cached copy
    fresh = LearnedDetector(out, tmp_path / "cache")
    np.testing.assert_array_equal(fresh.confidences(scene), conf)
    assert fresh._net is None  # served from the cache: the network was never built
    # the cache is keyed by the scene's digest: a rebuilt scene of the same name is not served stale rows
    np.save(cached, np.zeros_like(conf, np.float16))
    assert not det.confidences(scene).any()
    rebuilt = dataclasses.replace(scene, digest="f" * 64)  # a copy: World.open shares scene objects
    np.testing.assert_array_equal(det.confidences(rebuilt), conf)


def test_folding_the_batchnorms_keeps_the_detectors_confidences(tiny_detector):
    """The detector file loads for inference with every BatchNorm folded into its convolution
    (and channels-last): the same confidences to float rounding, on weights whose BatchNorm
    statistics are far from the identity."""
    import copy

    import torch

    from akgvp.pretrain.detector import DetectorNet, DetectorSpec, LearnedDetector, fold_batchnorm

    torch.manual_seed(0)
    net = DetectorNet(DetectorSpec(input_size=64, head="fpn"))
    bns = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert bns
    for m in bns:
        m.running_mean.uniform_(-1, 1)
        m.running_var.uniform_(0.2, 3)
        m.weight.data.uniform_(0.5, 1.5)
        m.bias.data.uniform_(-0.5, 0.5)
    net.eval()
    folded = fold_batchnorm(copy.deepcopy(net))
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    frames = np.random.default_rng(0).integers(0, 256, (8, 64, 64, 3), dtype=np.uint8)
    ref = net.confidences(frames)
    np.testing.assert_allclose(folded.confidences(frames), ref, atol=1e-5)
    assert ref.std() > 0.01  # not a constant map that any folding would keep

    det = LearnedDetector(tiny_detector[0])
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in det.net.modules())


def test_learned_detector_fills_obs_visible(tiny_detector, tiny_world_root):
    from akgvp.envs.vec import EnvObs
    from akgvp.graph.observe import view_features
    from akgvp.pretrain.detector import LearnedDetector
    from akgvp.rl.sensors import ObservationBuilder
    from akgvp.scenes.world import World

    world = World.open(world_paths("synthetic", "tiny", tiny_world_root).scenes, ["FloorPlan1", "FloorPlan22"])
    det = LearnedDetector(tiny_detector[0])
    hits = np.concatenate([det(s) for s in world.scenes])

    class Store:
        object_features = np.eye(len(CATEGORIES), 8, dtype=np.float32)
        image_shape = (4, 2, 2)

        def gather(self, g):
            return np.zeros((len(g), 4, 2, 2), np.float16)

    vf = view_features(world, Store.object_features, det)
    b = ObservationBuilder(world, Store(), vf, "learned", detections=hits)
    g = np.arange(0, world.n_states, 7)
    n = len(g)
    z = np.zeros(n, np.int64)
    obs = b(EnvObs(scene=z, state=g, target=z, room_type=z, prev_action=z, episode_start=np.ones(n, bool),
                   active=np.ones(n, bool), t=z))
    assert torch.equal(obs.visible, torch.from_numpy(hits[g]))
    assert torch.equal(obs.view_has_object, torch.from_numpy(hits[g].any(1)))
    with pytest.raises(ValueError, match="detections"):
        ObservationBuilder(world, Store(), vf, "learned")


def test_missing_corpus_and_corrupt_checkpoint_name_the_file(tmp_path, capsys):
    with pytest.raises(InputError, match="manifest.json"):
        load_corpus(tmp_path / "nope")
    (tmp_path / "odd").mkdir()
    (tmp_path / "odd" / "manifest.json").write_text('{"scenes": ["s"], "held_out": "random"}')
    with pytest.raises(InputError, match=r"manifest.json.*held_out.*'last' or 'cover'"):
        load_corpus(tmp_path / "odd")
    rc = main(["pretrain", "clip", "--profile", "tiny", "--data-root", str(tmp_path)])
    assert rc == 2 and "manifest.json" in capsys.readouterr().err
    bad = tmp_path / "detector.pt"
    bad.write_bytes(b"not a torch file")
    from akgvp.pretrain.detector import LearnedDetector

    with pytest.raises(InputError, match="detector.pt"):
        LearnedDetector(bad)
    rc = main(["pretrain", "report", "--profile", "tiny", "--data-root", str(tmp_path), "--detector-weights", str(bad)])
    assert rc == 2 and "detector.pt" in capsys.readouterr().err
    rc = main(["features", "build", "--profile", "tiny", "--data-root", str(tmp_path), "--encoder", "clip-rn50", "--weights", str(bad)])
    assert rc == 2


def test_in_view_labels_rerender_the_navigation_scenes(tiny_world_root):
    from akgvp.pretrain.report import in_view_labels
    from akgvp.scenes.world import World

    test = World.open(world_paths("synthetic", "tiny", tiny_world_root).scenes, get_profile("tiny").scenes("test"))
    shown = in_view_labels(test, get_profile("tiny"))
    near = np.asarray(test.category_visible, bool)
    assert shown.shape == near.shape and shown.sum() > near.sum()  # any distance: more than within 1.5 m
    other = SimpleNamespace(scenes=[dataclasses.replace(test.scenes[0], seed=7)])  # another generator seed
    with pytest.raises(InputError, match="seed"):
        in_view_labels(other, get_profile("tiny"))


def test_perception_report_detector_rows(tiny_detector, tiny_world_root):
    from akgvp.envs.episodes import Episode, start_candidates
    from akgvp.pretrain.detector import LearnedDetector
    from akgvp.pretrain.report import detector_metrics, render_markdown
    from akgvp.scenes.world import World

    test = World.open(world_paths("synthetic", "tiny", tiny_world_root).scenes, get_profile("tiny").scenes("test"))
    scene = test.scenes[0]
    goal = int(np.flatnonzero(scene.categories_present)[0])
    episodes = [Episode(scene.name, CATEGORIES[goal], int(s), int(scene.distances[s, goal])) for s in start_candidates(scene, goal)[:4]]
    d = detector_metrics(LearnedDetector(tiny_detector[0]), test, episodes)
    assert d["per_category"] and 0.0 <= d["ap_mean"] <= 1.0
    assert d["goals"]["episodes"] == 4 and set(d["goals"]["per_category"]) == {CATEGORIES[goal]}
    for v in d["per_category"].values():
        assert 0 <= v["precision"] <= 1 and 0 <= v["recall"] <= 1 and v["positives"] >= 5
    rep = {"world": "synthetic", "profile": "tiny", "test_scenes": test.names, "test_states": test.n_states,
           "train_states": 0, "labels": {"probe_auc": "p", "retrieval_ap": "r", "detector": "d"}, "detector": d,
           "encoders": {"clip-rn50-tiny@random-init": {"weights_stamp": "random-init",
                                                        "probe_auc": {"mean": 0.9, "min": 0.8, "n": 3, "per_category": {}},
                                                        "retrieval_ap": {"mean": 0.1, "min": 0.0, "n": 3, "per_category": {}}}}}
    name = next(iter(d["per_category"]))
    rep["object_size"] = {"per_category": {name: 0.01}}
    md = render_markdown(rep)
    assert "| `clip-rn50-tiny@random-init` | **RANDOM-INIT** (no pretraining) | 0.900 (0.800, 3) | – | 0.100 (0.000, 3) |" in md
    assert d["stamp"] in md and f"| {name} | {d['per_category'][name]['positives']} | 1.00 % (92 px) |" in md  # 96 px input
    g = d["goals"]
    assert "Goals of the 4 test episodes" in md and f"**{100 * g['reported_at_first_success']:.1f} %**" in md
    assert "| goal category | test episodes |" in md and f"| {CATEGORIES[goal]} | 4 |" in md


def test_object_sizes_and_their_rank_correlation_with_a_score():
    from akgvp.constants import CATEGORIES
    from akgvp.pretrain.report import object_sizes, size_correlation

    areas = np.zeros((10, 22), np.float32)
    near = np.zeros((10, 22), bool)
    areas[:, 0], near[:, 0] = np.arange(10) / 100, True          # median of 0..0.09 over all 10 rows
    areas[:6, 1], near[:6, 1] = 0.5, True
    areas[6:, 1] = 0.9                                             # in view but not near: not counted
    near[:3, 2] = True                                             # fewer than 5 positives: left out
    sizes = object_sizes(areas, near)
    assert sizes == pytest.approx({CATEGORIES[0]: 0.045, CATEGORIES[1]: 0.5})
    sizes[CATEGORIES[2]] = 0.2
    assert size_correlation({CATEGORIES[0]: 0.1, CATEGORIES[1]: 0.9, CATEGORIES[2]: 0.5}, sizes) == pytest.approx(1.0)
    assert size_correlation({CATEGORIES[0]: 0.9, CATEGORIES[1]: 0.1, CATEGORIES[2]: 0.5}, sizes) == pytest.approx(-1.0)
    assert size_correlation({CATEGORIES[0]: 0.9}, sizes) is None


@pytest.mark.slow
def test_default_perception_path_end_to_end(tiny_data, tmp_path, monkeypatch):
    """The demo's defaults on the tiny world, by the CLIs dvc.yaml runs: corpus -> the three
    pre-trainings -> the detections -> ``--weights inworld`` features -> graphs from the learned detector and the
    oracle -> Table I's AKGVP (CI) row (learned) and its upper-bound row (oracle), then the table."""
    import shutil

    from akgvp.harness.tracking import Tracking

    root = tmp_path / "data"
    shutil.copytree(world_paths("synthetic", "tiny", tiny_data).base, root / "synthetic" / "tiny",
                    ignore=shutil.ignore_patterns("features", "graphs"))
    r = ["--profile", "tiny", "--data-root", str(root)]
    assert main(["corpus", "build", *r, "--per-type", "1"]) == 0
    for kind in ("clip", "imagenet", "detector"):
        assert main(["pretrain", kind, *r, "--steps", "6", "--batch", "32", "--threads", "1"]) == 0
    assert main(["detections", "build", *r]) == 0  # the dvc stage between the detector and its readers
    assert main(["features", "build", *r, "--encoder", "clip-rn50", "--weights", "inworld", "--threads", "1"]) == 0
    for det in ("learned", "oracle"):
        assert main(["graph", "build", *r, "--encoder", "clip-rn50", "--weights", "inworld", "--zones", "4",
                     "--no-figures", "--detector", det]) == 0
    assert (root / "synthetic" / "tiny" / "graphs" / "clip-rn50-tiny@inworld+det-learned" / "continuous").is_dir()
    monkeypatch.chdir(tmp_path)
    spec = str(Path(__file__).resolve().parents[1] / "experiments" / "main.yaml")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    rows = ["--variant", "AKGVP (CI)", "--variant", "AKGVP (CI), oracle detector"]
    assert main(["run", spec, *r, "--seeds", "0", *rows, "--tracking-uri", uri, "--executor", "inline"]) == 0
    client = Tracking(uri).client
    runs = client.search_runs([e.experiment_id for e in client.search_experiments()], "attributes.status = 'FINISHED'")
    got = {r.data.tags["akgvp.variant"]: (r.data.tags["akgvp.detector"], r.data.tags["akgvp.weights_stamp"])
           for r in runs if "akgvp.digest" in r.data.tags}
    assert got["AKGVP (CI)"][0] == "learned" and got["AKGVP (CI), oracle detector"][0] == "oracle", got
    assert all(stamp.startswith("clip-rn50-tiny@inworld (inworld:tiny-64px:s6:") for _d, stamp in got.values()), got
    assert main(["tables", spec, "--profile", "tiny", "--tracking-uri", uri, "--out", str(tmp_path / "t")]) == 0
    md = (tmp_path / "t" / "tableI-main.md").read_text()
    assert "learned (pre-trained in-world" in md and "the oracle (ground truth) in 'AKGVP (CI), oracle detector'" in md


def test_joint_logistic_probe_matches_scikit_learn_per_category():
    """fit_logistic solves K separate LogisticRegression(C) problems at once: same minimiser."""
    from sklearn.linear_model import LogisticRegression

    from akgvp.pretrain.report import fit_logistic

    g = np.random.default_rng(0)
    x = g.standard_normal((400, 30)).astype(np.float32)
    y = np.stack([x[:, 0] + 0.5 * g.standard_normal(400) > 0.8, x[:, 1] - x[:, 2] > 0.3, g.random(400) < 0.1], 1)
    w, b = fit_logistic(x, y, c=0.05)
    for k in range(y.shape[1]):
        ref = LogisticRegression(C=0.05, max_iter=2000, tol=1e-8).fit(x, y[:, k])
        assert np.allclose(w[:, k], ref.coef_[0], atol=2e-4) and abs(b[k] - ref.intercept_[0]) < 2e-4
    w2, _ = fit_logistic(x, y, c=1.0)  # weaker regularisation: larger weights (the C is used)
    assert np.abs(w2).sum() > 1.5 * np.abs(w).sum()


def test_probe_rows_keep_every_view_of_every_kth_position():
    from akgvp.pretrain.report import probe_rows

    assert list(probe_rows(32, cap=64, views=16)) == list(range(32))
    rows = probe_rows(64_000, cap=16_384, views=16)
    assert len(rows) <= 16_384 and len(rows) % 16 == 0
    assert np.array_equal(np.bincount(rows % 16), np.full(16, len(rows) // 16))  # every view equally
    assert set(np.diff(rows[::16])) == {64}  # every 4th position


def test_a_resumed_pretraining_reports_the_rate_of_the_steps_it_ran():
    from akgvp.pretrain.cli import _rate

    assert _rate(100, 0, 8, 2.0) == "100 steps x 8 in 2.0 s (400 images/s)"
    assert _rate(100, 40, 8, 2.0) == "60 of 100 steps (resumed at 40) x 8 in 2.0 s (240 images/s)"
    assert "nan" not in _rate(100, 100, 8, 0.0) and "already done" in _rate(100, 100, 8, 0.0)


def test_detections_build_caches_every_state_once(tiny_detector, tiny_world_root, tmp_path, capsys):
    """``akgvp detections build``: the confidences of every scene of the world, rendered at the
    detector's side, in the cache the runs read; a rerun computes nothing; a bad file is exit 2."""
    from akgvp.pretrain.detector import LearnedDetector
    from akgvp.scenes.world import World

    base = world_paths("synthetic", "tiny", tmp_path).base
    base.mkdir(parents=True)
    (base / "scenes").symlink_to(world_paths("synthetic", "tiny", tiny_world_root).scenes)
    r = ["detections", "build", "--profile", "tiny", "--data-root", str(tmp_path), "--detector-weights", str(tiny_detector[0])]
    assert main([*r, "--workers", "2"]) == 0
    assert "16 scenes (16 computed), 2608 states at 96 px" in capsys.readouterr().err
    det = LearnedDetector(tiny_detector[0], base / "detections")
    world = World.open(base / "scenes", get_profile("tiny").all_scenes())
    assert len(list(det.cache_root.glob("*.npy"))) == len(world.scenes)
    scene = world.scenes[3]
    np.testing.assert_array_equal(det.confidences(scene), det.compute(scene).astype(np.float16).astype(np.float32))
    assert main([*r, "--workers", "1"]) == 0
    assert "(0 computed)" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"no")
    assert main([*r[:-1], str(bad)]) == 2 and "bad.pt" in capsys.readouterr().err


def test_first_success_state_follows_the_shortest_path(tiny_world_root):
    from akgvp.envs.episodes import Episode, start_candidates
    from akgvp.pretrain.report import first_success_state, goal_detection
    from akgvp.scenes.world import World

    scene = World.open(world_paths("synthetic", "tiny", tiny_world_root).scenes, ["FloorPlan22"]).scenes[0]
    c = int(np.flatnonzero(scene.categories_present)[0])
    episodes = []
    for start in start_candidates(scene, c)[::5]:
        end = first_success_state(scene, int(start), c)
        assert scene.category_visible[end, c] and scene.distances[end, c] == 0
        # it is reached in exactly the shortest number of moves: walk it again, counting
        s, d, n = int(start), np.asarray(scene.distances[:, c]), 0
        while d[s] > 0:
            s, n = next(int(t) for t in scene.transitions[s] if d[t] == d[s] - 1), n + 1
        assert s == end and n == scene.distances[start, c]
        episodes.append(Episode(scene.name, CATEGORIES[c], int(start), n))
    assert len(episodes) >= 3
    oracle = {scene.name: scene.category_visible}
    got = goal_detection(oracle, {scene.name: scene}, episodes, {CATEGORIES[c]: 0.5})
    assert got["reported_at_first_success"] == 1.0 and got["per_category"][CATEGORIES[c]] == {
        "episodes": len(episodes), "recall": 0.5, "reported_at_first_success": 1.0}
    blind = {scene.name: np.zeros_like(scene.category_visible)}
    assert goal_detection(blind, {scene.name: scene}, episodes, {})["reported_at_first_success"] == 0.0


def test_a_detector_file_without_a_spec_reads_the_stored_frames(tmp_path, tiny_world_root):
    """Files from before the detector had a side of its own: global pool, the scenes' frames."""
    from akgvp.pretrain.checkpoint import save_weights
    from akgvp.pretrain.detector import DetectorNet, DetectorSpec, LearnedDetector
    from akgvp.scenes.world import World

    net = DetectorNet(DetectorSpec(input_size=DET_SIZE))
    out = tmp_path / "old.pt"
    save_weights(out, net.state_dict(), {"kind": "detector", "corpus": "old", "steps": 1, "input_size": DET_SIZE,
                                         "thresholds": [0.5] * len(CATEGORIES)})
    det = LearnedDetector(out)
    assert (det.spec.frames, det.spec.head, det.input_size) == ("stored", "pool", DET_SIZE)
    scene = World.open(world_paths("synthetic", "tiny", tiny_world_root).scenes, ["FloorPlan222"]).scenes[0]
    np.testing.assert_allclose(det.compute(scene), net.confidences(np.asarray(scene.frames)), atol=1e-6)


def test_pretraining_threads_are_a_rule_not_a_timing_and_a_resume_keeps_its_count(tmp_path, monkeypatch):
    """The thread count changes the float sums of the backward, so it is ``--threads``, else the
    count a resumed run started with, else every core — never what a start-up timing found
    faster under the load of that moment. The resume state and the result record it."""
    import os

    from akgvp.pretrain import loop

    monkeypatch.setattr(os, "cpu_count", lambda: 3)
    cfg = LoopConfig(steps=4, batch=1, save_every=2)
    assert loop.training_threads(cfg) == 3
    assert loop.training_threads(cfg, {"threads": 1}) == 1
    assert loop.training_threads(dataclasses.replace(cfg, threads=2), {"threads": 1}) == 2

    model, x, before = torch.nn.Linear(4, 1), torch.ones(2, 4), torch.get_num_threads()
    try:
        res = loop.run(tmp_path / "w.pt", model, cfg, lambda step: (model(x) ** 2).mean(), "test", progress=False)
        assert res.threads == 3 and torch.load(str(tmp_path / "w.pt") + ".resume", weights_only=True)["threads"] == 3

        state = torch.load(str(tmp_path / "w.pt") + ".resume", weights_only=True)
        torch.save({**state, "threads": 1}, str(tmp_path / "w.pt") + ".resume")  # started elsewhere with one thread
        assert loop.run(tmp_path / "w.pt", model, cfg, lambda step: (model(x) ** 2).mean(), "test", progress=False).threads == 1
    finally:
        torch.set_num_threads(before)
