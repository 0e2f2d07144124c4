"""dvc.yaml names the folders the code writes: with the default params (in-world weights, the
learned detector) the feature / graph outputs DVC declares are the ones the runs read."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from akgvp.rl.config import RunConfig

ROOT = Path(__file__).resolve().parents[1]


def _params_and_stages() -> tuple[dict, dict]:
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    return params, stages


def _fill(text: str, params: dict) -> str:
    """``${name}`` from ``params`` (twice: a foreach item may hold ``${tag_suffix}``); others stay."""
    for _ in range(2):
        text = re.sub(r"\$\{([\w.]+)\}", lambda m: str(params.get(m.group(1), m.group(0))), text)
    return text


def _outs(stage: dict, params: dict) -> list[str]:
    return [_fill(o if isinstance(o, str) else next(iter(o)), params) for o in stage.get("outs", [])]


def test_default_params_are_in_world_perception():
    params, _ = _params_and_stages()
    assert (params["weights"], params["imagenet_weights"], params["detector"]) == ("inworld", "inworld", "learned")


def test_declared_folders_are_the_ones_runs_read(tmp_path):
    from akgvp.rl.context import encoder_tag, graph_tag, run_paths

    params, stages = _params_and_stages()
    declared = {o for s in stages.values() if "outs" in s for o in _outs(s, params)}
    family_deps = {_fill(d, params) for d in stages["family"]["do"]["deps"]}
    for name, key in (("clip-rn50", "weights"), ("imagenet-rn50", "imagenet_weights")):
        for detector in ("learned", "oracle"):  # the demo's rows and Table I's upper-bound row
            cfg = RunConfig.model_validate({"world": params["world"], "profile": params["profile"], "detector": detector,
                                            "data_root": "data",
                                            "encoder": {"name": name, "weights": params[key], "scale": params["encoder_scale"]}})
            paths = run_paths(cfg)
            assert str(paths.features(encoder_tag(cfg))) in declared, (name, detector)
            graphs = str(paths.graphs(graph_tag(cfg)))
            assert graphs in declared and graphs in family_deps, (name, detector, graphs)


def test_pretrained_files_feed_the_feature_stages():
    from akgvp.encoders.base import pretrained_file
    from akgvp.paths import world_paths

    params, stages = _params_and_stages()
    made = {o for k, item in stages["pretrain"]["foreach"].items()
            for o in _outs(stages["pretrain"]["do"], {**params, "key": k, "item.file": item["file"]})}
    base = world_paths(params["world"], params["profile"], "data")
    for stage, name in (("features-clip", "clip-rn50"), ("features-imagenet", "imagenet-rn50")):
        file = str(pretrained_file(base.pretrained, name, params["encoder_scale"]))
        assert file in made and file in {_fill(d, params) for d in stages[stage]["deps"]}, (stage, file)
    assert "reports/${profile}/perception.json" in str(stages["perception"]["outs"])


def test_report_stages_read_what_the_family_stages_write():
    """paper-claims reads the four table CSVs the family stages declare (so DVC orders them)."""
    params, stages = _params_and_stages()
    family = stages["family"]
    tables = {o for item in family["foreach"].values() for o in _outs(family["do"], {**params, "item.table": item["table"]})}
    deps = {_fill(d, params) for d in stages["paper-claims"]["deps"] if d.startswith("reports/")}
    assert deps and deps <= tables, deps - tables
    assert {f"reports/{params['profile']}/claims.{x}" for x in ("md", "json")} == set(_outs(stages["paper-claims"], params))


def test_detections_stage_feeds_every_reader_of_the_learned_detector():
    """The cached confidences (stage detections) are the folder LearnedDetector reads in a run,
    and every stage that reads them depends on it; the detector's frame side reaches the corpus
    and the detector's pre-training from one param."""
    from akgvp.rl.context import run_paths

    params, stages = _params_and_stages()
    cfg = RunConfig.model_validate({"world": params["world"], "profile": params["profile"], "detector": "learned", "data_root": "data"})
    cache = str(run_paths(cfg).base / "detections")  # learned_detector's cache_root
    assert _outs(stages["detections"], params) == [cache]
    for name in ("graph-clip-learned", "graph-imagenet-learned", "perception"):
        assert cache in {_fill(d, params) for d in stages[name]["deps"]}, name
    assert cache in {_fill(d, params) for d in stages["family"]["do"]["deps"]}
    assert isinstance(params["detector_size"], int)
    assert "--detector-size ${detector_size}" in stages["corpus"]["cmd"] and "detector_size" in stages["corpus"]["params"]
    det = stages["pretrain-detector"]
    assert "--size ${detector_size}" in det["cmd"] and "detector_size" in det["params"]
    assert Path(_outs(det, params)[0]) == run_paths(cfg).base / "pretrained" / "detector.pt"  # the file learned runs read


def test_the_detector_pretraining_follows_the_encoder_its_trunk_starts_from():
    """The demo's detector starts from the in-world ImageNet encoder: its stage depends on that
    file (so DVC runs pretrain@imagenet first and retrains the detector when it changes)."""
    from akgvp.paths import world_paths
    from akgvp.pretrain.cli import default_weights, detector_spec

    params, stages = _params_and_stages()
    assert detector_spec(params["profile"]).init == "imagenet"
    imagenet = str(default_weights(world_paths(params["world"], params["profile"], "data").base, "imagenet", params["encoder_scale"]))
    made = {o for k, item in stages["pretrain"]["foreach"].items()
            for o in _outs(stages["pretrain"]["do"], {**params, "key": k, "item.file": item["file"]})}
    assert imagenet in made and imagenet in {_fill(d, params) for d in stages["pretrain-detector"]["deps"]}
