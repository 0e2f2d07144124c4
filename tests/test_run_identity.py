"""The run identity is one rule: the resolved config (defaults filled in, ``auto`` resolved) plus
the content of every file the run reads (docs/harness.md, "Run identity")."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from test_reliability import _shadow, tiny_built  # noqa: F401  (tiny_built: a fixture)

from akgvp.harness.identity import identify, run_inputs
from akgvp.spec import check

os.environ.setdefault("HF_HUB_OFFLINE", "1")

SPEC = """\
family: {family}
table: {table}
title: identity
profile: tiny
seeds: [0]
weights: {{clip-rn50: random-init}}
defaults: {defaults}
variants:
  - {{name: A, overrides: {overrides}}}
"""


def _job(tmp_path: Path, name: str, family="main", table="I", defaults="{}", overrides="{}"):
    p = tmp_path / f"{name}.yaml"
    p.write_text(SPEC.format(family=family, table=table, defaults=defaults, overrides=overrides))
    return identify(check(p)[1][0])


def test_two_spellings_of_one_run_hash_equal(tmp_path):
    """Table IV's "all four" writes the AKGVP defaults out and the encoder scale explicitly; it is
    Table I's AKGVP (CI) run all the same, so it is reused, not retrained."""
    short = _job(tmp_path, "short", overrides="{navigator: {name: akgvp-ci, options: {done_gate: true}}}")
    long = _job(tmp_path, "long", family="components", table="IV",
                defaults="{encoder: {scale: tiny}, navigator: {name: akgvp-ci, options: {done_gate: true}}}",
                overrides="{navigator: {options: {use_img: true, use_obj: true, use_gra: true, use_act: true}}}")
    assert short.digest == long.digest and short.cfg != long.cfg
    other = _job(tmp_path, "other", overrides="{navigator: {name: akgvp-ci, options: {use_img: false}}}")
    assert other.digest != short.digest  # a value that differs from the default still counts
    device = _job(tmp_path, "device", overrides="{navigator: {name: akgvp-ci}, train: {device: cpu}}")
    assert device.digest == short.digest  # where it computes is not what it is (tagged instead)


def test_a_zero_shot_runs_digest_covers_the_list_that_selects_its_checkpoints(tiny_built, tmp_path):  # noqa: F811
    root = _shadow(tiny_built, tmp_path / "data", ("episodes",))
    job = _job(tmp_path, "zs", family="zeroshot", table="II",
               defaults=f"{{data_root: {root}, train: {{zero_shot: true}}, eval: {{episodes: zeroshot-test}}}}")
    assert set(run_inputs(job.cfg)) >= {"episodes.val-seen", "episodes.zeroshot-test"}
    file = root / "synthetic" / "tiny" / "episodes" / "val-seen.json"
    data = json.loads(file.read_text())
    data["episodes"] = data["episodes"][1:]  # another model-selection list
    file.write_text(json.dumps(data))
    assert identify(job).digest != job.digest
    val = root / "synthetic" / "tiny" / "episodes" / "val.json"
    val.write_text(val.read_text().replace('"seed": 0', '"seed": 7'))  # a list this run never reads
    assert identify(job).digest == identify(identify(job)).digest


def test_the_learned_detectors_file_and_graphs_are_in_the_identity(tiny_built, tmp_path):  # noqa: F811
    root = _shadow(tiny_built, tmp_path / "data", ())
    det = tmp_path / "detector.pt"
    det.write_bytes(b"weights one")
    job = _job(tmp_path, "det", defaults=f"{{data_root: {root}, detector: learned, detector_weights: {det}}}",
               overrides="{navigator: {name: akgvp-base}}")
    inputs = run_inputs(job.cfg)
    assert inputs["detector"] == det and inputs["graphs"].name.endswith("+det-learned")
    det.write_bytes(b"weights two")  # a retrained detector: a new run
    assert identify(job).digest != job.digest
    spelled = _job(tmp_path, "det2", defaults=f"{{data_root: {root}, detector: learned, detector_weights: {det}}}",
                   overrides="{navigator: {name: akgvp-base, options: {hidden: 512}}}")
    assert spelled.digest == identify(job).digest


@pytest.mark.parametrize("field", ["data_root", "train.device"])
def test_the_identity_leaves_out_only_where_a_run_computes(field):
    from akgvp.rl.config import RunConfig

    ident = RunConfig().identity()
    section, _, key = field.rpartition(".")
    assert key not in (ident[section] if section else ident)
    assert ident["encoder"]["scale"] == "tiny" and ident["navigator"]["options"]["use_img"] is True


def test_a_data_files_sha_is_read_once_per_version_of_it(tmp_path):
    """Identity hashes each file once per version in a process (a matrix's runs read the same
    stores and lists), and a file replaced, rewritten or removed is hashed again."""
    import hashlib

    from akgvp.harness import identity
    from akgvp.io import atomic_write_bytes

    f = tmp_path / "manifest.json"
    atomic_write_bytes(f, b"one")
    before = identity._sha_of.cache_info()
    assert identity._file_sha(f) == identity._file_sha(f) == hashlib.sha256(b"one").hexdigest()
    after = identity._sha_of.cache_info()
    assert (after.misses - before.misses, after.hits - before.hits) == (1, 1)  # read once
    atomic_write_bytes(f, b"two")  # a new file in its place (a rebuilt store)
    assert identity._file_sha(f) == hashlib.sha256(b"two").hexdigest()
    f.write_bytes(b"three!")  # rewritten in place
    assert identity._file_sha(f) == hashlib.sha256(b"three!").hexdigest()
    f.unlink()
    assert identity._file_sha(f) == "missing"


def test_a_train_field_added_later_leaves_the_digest_while_unset():
    """``train.lr_final`` came after runs were logged: unset, it is not in the identity (their
    digests stand, so a store's runs are skipped or resumed, not run again); set, it is."""
    from akgvp.rl.config import RunConfig
    from akgvp.spec import digest

    plain, annealed = RunConfig(), RunConfig.model_validate({"train": {"lr_final": 1e-5}})
    assert "lr_final" not in plain.identity()["train"] and annealed.identity()["train"]["lr_final"] == 1e-5
    assert digest(plain) != digest(annealed)
