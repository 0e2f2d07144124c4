"""Experiment specs: the four paper specs, composition order, digests and the errors they raise."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import pytest

from akgvp import spec as S
from akgvp.cli import main
from akgvp.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
PAPER_SPECS = {
    "experiments/main.yaml": ("I", 11), "experiments/zeroshot.yaml": ("II", 6),
    "ablations/pretraining.yaml": ("III", 4), "ablations/components.yaml": ("IV", 7),
}
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def write(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


MINIMAL = """\
    family: main
    table: I
    title: t
    profile: tiny
    base: base.yaml
    defaults: {train: {lr: 0.001}}
    budget: {tiny: {train: {total_steps: 300, val_every: 100}}}
    seeds: [0, 1]
    variants:
      - name: A
        overrides: {navigator: {name: baseline}}
      - name: B
        overrides: {train: {lr: 0.002}}
        budget: {tiny: {train: {total_steps: 50}}}
    """


@pytest.fixture
def minimal(tmp_path: Path) -> Path:
    write(tmp_path, "train: {lr: 0.0005, entropy_coef: 0.02}\n", "base.yaml")
    return write(tmp_path, MINIMAL)


@pytest.mark.parametrize("rel", sorted(PAPER_SPECS))
def test_paper_specs_check_and_expand(rel: str):
    spec, jobs = S.check(ROOT / rel)
    table, rows = PAPER_SPECS[rel]
    assert spec.table == table and len(spec.variants) == rows
    assert spec.seeds == [0, 1, 2] and spec.profile == "demo" and spec.world == "synthetic"
    assert len(jobs) == rows * 3
    assert len({j.digest for j in jobs}) == len(jobs)  # every run is distinct
    assert all(j.cfg.encoder.weights == "inworld" and j.cfg.detector == "learned" for j in jobs if "oracle" not in j.variant)
    assert {j.cfg.seed for j in jobs} == {0, 1, 2}


def test_diagnostic_rows_are_marked_and_have_no_reference(tmp_path: Path):
    diag = {rel: [v.name for v in S.load_spec(ROOT / rel).variants if v.diagnostic] for rel in PAPER_SPECS}
    assert diag["experiments/main.yaml"] == ["Random walk + Done gate", "Shortest path + Done gate", "AKGVP (CI), oracle detector"]
    assert diag["ablations/components.yaml"] == ["Random walk + Done gate", "AKGVP (Base), no gate (paper text)"]
    _, jobs = S.check(ROOT / "ablations/components.yaml")
    nav = {j.variant: j.cfg.navigator for j in jobs}
    assert nav["AKGVP (Base), no gate (paper text)"].name == "akgvp-base" and nav["AKGVP (Base), no gate (paper text)"].options["done_gate"] is False
    assert nav["Random walk + Done gate"].name == "random-walk-gated"
    bad = MINIMAL.replace("      - name: B\n", "      - name: B\n        diagnostic: true\n        reference: Baseline\n")
    with pytest.raises(InputError, match="a diagnostic row has no paper reference"):
        S.load_spec(write(tmp_path, bad))


def test_table_rows_have_the_papers_switches():
    _, jobs = S.check(ROOT / "ablations/components.yaml")
    first = next(j for j in jobs if j.variant == "f_obj only").cfg.navigator.options
    assert first == {"done_gate": True, "use_img": False, "use_obj": True, "use_gra": False, "use_act": False}
    _, jobs = S.check(ROOT / "ablations/pretraining.yaml")
    enc = {j.variant: j.cfg.encoder for j in jobs}
    assert enc["ImageNet, frozen"].name == "imagenet-rn50" and enc["ImageNet, frozen"].frozen
    assert enc["CLIP, frozen"].name == "clip-rn50" and enc["CLIP, frozen"].frozen
    assert not enc["ImageNet, trained"].frozen and not enc["CLIP, trained"].frozen
    _, jobs = S.check(ROOT / "experiments/zeroshot.yaml")
    assert all(j.cfg.train.zero_shot and j.cfg.eval.episodes == "zeroshot-test" for j in jobs)


def test_composition_order(minimal: Path):
    spec, jobs = S.check(minimal)
    by = {(j.variant, j.seed): j.cfg for j in jobs}
    a, b = by[("A", 0)], by[("B", 1)]
    assert a.train.entropy_coef == 0.02  # from the base file
    assert a.train.lr == 0.001  # defaults beat base
    assert b.train.lr == 0.002  # variant beats defaults
    assert a.train.total_steps == 300 and a.train.val_every == 100  # the profile's budget
    assert b.train.total_steps == 50 and b.train.val_every == 100  # the row's own budget on top
    assert a.profile == "tiny" and a.navigator.name == "baseline" and b.seed == 1


def test_pretrained_weights_map_per_encoder(minimal: Path):
    spec = S.load_spec(minimal)
    spec = S.with_overrides(spec, weights={"clip-rn50": "pretrained", "imagenet-rn50": "pretrained"})
    v = spec.variants[0].model_copy(update={"overrides": {"encoder": {"name": "imagenet-rn50"}}})
    spec = spec.model_copy(update={"variants": [v]})
    assert S.resolve(spec, minimal, v, 0).encoder.weights == "IMAGENET1K_V2"
    v2 = v.model_copy(update={"overrides": {}})
    spec = spec.model_copy(update={"variants": [v2]})
    assert S.resolve(spec, minimal, v2, 0).encoder.weights == "openai"


def test_digest_is_the_resolved_config(minimal: Path):
    _, jobs = S.check(minimal)
    _, again = S.check(minimal)
    assert [j.digest for j in jobs] == [j.digest for j in again]
    cfg = jobs[0].cfg
    assert S.digest(cfg) == jobs[0].digest
    assert S.digest(cfg.model_copy(update={"seed": 7})) != jobs[0].digest
    assert S.digest(cfg.model_copy(update={"data_root": "/elsewhere"})) == jobs[0].digest
    assert jobs[0].run_name == "Table I | A | seed 0"
    assert jobs[0].run_dir("runs") == Path("runs/main/a") / f"seed0-{jobs[0].digest[:12]}"


def test_command_line_overrides(minimal: Path):
    spec = S.with_overrides(S.load_spec(minimal), profile="demo", seeds=[5], variants=["B"], world="thor")
    jobs = S.expand(spec, minimal)
    assert [(j.variant, j.seed, j.cfg.profile, j.cfg.world) for j in jobs] == [("B", 5, "demo", "thor")]
    with pytest.raises(InputError, match="--variant"):
        S.with_overrides(spec, variants=["nope"])
    tiny = S.expand(S.with_overrides(spec, encoder_scale="tiny", detector="none"), minimal)
    assert [(j.cfg.encoder.scale, j.cfg.detector) for j in tiny] == [("tiny", "none")]
    assert tiny[0].digest != jobs[0].digest
    with pytest.raises(InputError, match="defaults.detector"):
        S.expand(S.with_overrides(spec, detector="dino"), minimal)


BAD = [
    ("family: main\ntable: I\ntitle: t\nvariants: [{name: A}]\ncolour: red\n", "colour", "no field 'colour' here"),
    ("family: nope\ntable: I\ntitle: t\nvariants: [{name: A}]\n", "family", "expected one of 'main'"),
    ("family: main\ntable: I\ntitle: t\nvariants: []\n", "variants", "at least 1"),
    ("family: main\ntable: I\ntitle: t\nvariants: [{name: A}, {name: A}]\n", "variants", "given once each"),
    ("family: main\ntable: I\ntitle: t\nbudget: {huge: {}}\nvariants: [{name: A}]\n", "budget", "profile names"),
    ("family: main\ntable: I\ntitle: t\nvariants: [{name: A}, {name: B, overrides: {train: {lr: fast}}}]\n",
     "variants[1].overrides.train.lr", "expected a number (not text)"),
    ("family: main\ntable: I\ntitle: t\nvariants: [{name: A, overrides: {train: {lrr: 1}}}]\n",
     "variants[0].overrides.train.lrr", "no field 'lrr' here"),
    ("family: main\ntable: I\ntitle: t\nvariants: [{name: A, overrides: {navigator: {name: warp-drive}}}]\n",
     "variants[0].overrides.navigator.name", "one of"),
    ("family: main\ntable: I\ntitle: t\nvariants: [{name: A, overrides: {navigator: {name: akgvp-base, options: {use_sonar: true}}}}]\n",
     "variants[0].overrides.navigator.options.use_sonar", "no field 'use_sonar' here"),
    ("family: main\ntable: I\ntitle: t\nvariants: [{name: A}]\nsweep: {params: [{path: train.nope, kind: float, low: 0, high: 1}]}\n",
     "sweep.params[0].path", "dotted RunConfig field"),
    ("family: main\ntable: I\ntitle: t\nvariants: [{name: A}]\nsweep: {params: [{path: train.lr, kind: float, low: 1, high: 0}]}\n",
     "sweep.params[0]", "low"),
    ("family: main\ntable: I\ntitle: t\ncolumns: [Frozen]\nvariants: [{name: A}]\n", "variants[0].columns", "Frozen"),
    ("family: main\ntable: I\ntitle: t\nbase: missing.yaml\nvariants: [{name: A}]\n", "(file)", "existing YAML"),
    ("family: main\ntable: [I\n", "line", "valid YAML"),
    ("- just\n- a list\n", "(top level)", "mapping"),
]


@pytest.mark.parametrize(("text", "field", "expected"), BAD, ids=[b[1] for b in BAD])
def test_spec_errors_name_file_field_and_expectation(tmp_path: Path, text: str, field: str, expected: str):
    p = write(tmp_path, text)
    with pytest.raises(InputError) as e:
        S.check(p)
    msg = str(e.value)
    assert field in e.value.field, msg
    assert expected in msg, msg
    assert (e.value.file or "").endswith(".yaml"), msg


def test_bad_base_file_is_named(tmp_path: Path):
    write(tmp_path, "train: {gamma: high}\n", "base.yaml")
    p = write(tmp_path, "family: main\ntable: I\ntitle: t\nbase: base.yaml\nvariants: [{name: A}]\n")
    with pytest.raises(InputError) as e:
        S.check(p)
    assert e.value.file.endswith("base.yaml") and e.value.field == "train.gamma"


def test_cli_spec_check(tmp_path: Path, minimal: Path, capsys):
    assert main(["spec", "check", str(minimal)]) == 0
    assert "4 runs" in capsys.readouterr().out
    bad = write(tmp_path, BAD[5][0], "bad.yaml")
    before = sorted(os.listdir(tmp_path))
    assert main(["spec", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"akgvp: error: {bad}: variants[1].overrides.train.lr: expected")
    assert sorted(os.listdir(tmp_path)) == before  # nothing written


def test_cli_run_with_a_bad_spec_writes_nothing(tmp_path: Path, monkeypatch, capsys):
    bad = write(tmp_path, BAD[6][0], "bad.yaml")
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(bad), "--summary", "summary.json"]) == 2
    assert "variants[0].overrides.train.lrr" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["bad.yaml"]  # no mlflow.db, no runs/, no summary


@pytest.mark.parametrize("rel", sorted(PAPER_SPECS))
def test_the_paper_size_profile_departs_from_no_released_training_setting(rel: str):
    from akgvp.rl.departures import departures

    spec = S.with_overrides(S.load_spec(ROOT / rel), profile="paper-size")
    jobs = S.expand(spec, ROOT / rel)
    assert jobs and all(departures(j.cfg) == [] for j in jobs), {j.variant: departures(j.cfg) for j in jobs if departures(j.cfg)}
    demo = S.expand(S.load_spec(ROOT / rel), ROOT / rel)  # the demo's small budget does depart, by name
    assert any(d.key == "lr" for j in demo for d in departures(j.cfg))
