"""A3C training end to end on toy scenes written to disk with the real pipeline stages:
checkpoint/resume equality, best-on-val selection, the CLI, evaluation outputs, learning."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_rl_toys import toy_setup
from toys import toy_scene

from akgvp import kernels
from akgvp.cli import main
from akgvp.constants import room_type_of
from akgvp.encoders import create_encoder
from akgvp.encoders.store import build_store
from akgvp.envs.episodes import sample_episodes, write_episodes
from akgvp.paths import world_paths
from akgvp.policy import create_navigator
from akgvp.profiles import get_profile
from akgvp.rl.a3c import Learner, SharedAdam
from akgvp.rl.checkpoint import load_checkpoint
from akgvp.rl.config import RunConfig
from akgvp.rl.evaluate import evaluate
from akgvp.rl.train import train
from akgvp.scenes.contract import write_scene
from akgvp.scenes.world import World

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    """The tiny profile's scene names filled with toy scenes; real episodes, features, graphs."""
    root = tmp_path_factory.mktemp("data")
    paths = world_paths("synthetic", "tiny", root)
    prof = get_profile("tiny")
    for i, name in enumerate(prof.all_scenes()):
        sc = dataclasses.replace(toy_scene(name, 3 + i % 2, 2, image=8), room_type=room_type_of(name))
        write_scene(paths.scene(name), sc)
    for split, n in (("val", 2), ("test", 3)):
        scenes = World.open(paths.scenes, prof.scenes(split)).scenes
        write_episodes(paths.episodes / f"{split}.json", sample_episodes(scenes, n, 0, split), {"split": split})
    enc = create_encoder("clip-rn50", "random-init", "tiny")
    build_store(World.open(paths.scenes, prof.all_scenes()), enc, paths.features(enc.tag))
    assert main(["graph", "build", "--profile", "tiny", "--data-root", str(root), "--zones", "2", "--no-figures"]) == 0
    return root


def _cfg(root, **train) -> RunConfig:
    t = {"total_steps": 320, "workers": 1, "envs_per_worker": 4, "rollout": 8, "checkpoint_every": 96, "val_every": 192, **train}
    return RunConfig.model_validate({"profile": "tiny", "data_root": str(root), "encoder": {"weights": "random-init"},
                                     "train": t, "eval": {"max_steps": 12, "max_steps_living_room": 16, "batch": 4}})


def _same_state(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


class Kill(Exception):
    pass


def test_an_annealed_lr_falls_linearly_to_lr_final_and_is_named_a_departure():
    from akgvp.rl.a3c import lr_at
    from akgvp.rl.config import TrainConfig
    from akgvp.rl.departures import departures

    tc = TrainConfig(total_steps=1000, lr=1e-3, lr_final=1e-4)
    assert [lr_at(s, tc) for s in (0, 500, 1000, 1200)] == pytest.approx([1e-3, 5.5e-4, 1e-4, 1e-4])
    assert lr_at(900, TrainConfig(total_steps=1000, lr=1e-3)) == 1e-3  # no lr_final: constant, as released
    cfg = RunConfig.model_validate({"train": {"lr": 1e-4, "lr_final": 1e-5}})
    assert [d.label for d in departures(cfg) if d.key == "lr"] == ["lr 0.0001 falling linearly to 1e-05 (released 0.0001, constant)"]


@pytest.mark.parametrize("schedule", [{}, {"lr": 1e-3, "lr_final": 1e-4}], ids=["constant-lr", "annealed-lr"])
def test_resume_ends_where_an_uninterrupted_run_ends(data_root, tmp_path, schedule):
    cfg = _cfg(data_root, **schedule)
    full = train(cfg, tmp_path / "full")

    def kill_after_two(point, steps):
        if steps >= 192:
            raise Kill

    with pytest.raises(Kill):
        train(cfg, tmp_path / "killed", log=kill_after_two)
    assert load_checkpoint(tmp_path / "killed/checkpoints/last.pt")["counters"]["steps"] == 192 < cfg.train.total_steps
    logged = []
    resumed = train(cfg, tmp_path / "killed", resume=True, log=lambda point, steps: logged.append(steps))
    # every chunk reseeds from (seed, worker, chunk), so a resume that retrained from step 0 would
    # end bit-identical too: only the chunks it ran show that it started at last.pt's step
    assert logged == [288, 320]
    a, b = load_checkpoint(full.last_checkpoint), load_checkpoint(resumed.last_checkpoint)
    assert a["counters"] == b["counters"] and a["counters"]["steps"] == full.steps >= 320
    assert _same_state(a["model"], b["model"])
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert all(_same_state(sa[k], sb[k]) for k in sa)
    # the last update (from step 288 of 320) ran at the schedule's rate: 1e-3 - 0.9 * 9e-4 annealed
    last_lr = a["optimizer"]["param_groups"][0]["lr"]
    assert last_lr == pytest.approx(1.9e-4 if schedule else cfg.train.lr) == b["optimizer"]["param_groups"][0]["lr"]
    assert [p["steps"] for p in full.curves] == [p["steps"] for p in resumed.curves]
    assert _same_state(load_checkpoint(full.best_checkpoint)["model"], load_checkpoint(resumed.best_checkpoint)["model"])


def test_a_2k_step_run_gives_the_metrics_of_the_taped_learner(data_root, tmp_path, monkeypatch):
    """The learner that acts without autograd and recomputes each rollout batched ends a 2k-step
    run (64 updates) with the curves, validation and test metrics of back-propagating through the
    acting pass (``taped=True``, the learner before that change), within float tolerance."""
    import functools

    import akgvp.rl.train as train_module

    cfg = _cfg(data_root, total_steps=2048, checkpoint_every=512, val_every=1024)
    new = train(cfg, tmp_path / "new")
    monkeypatch.setattr(train_module, "Learner", functools.partial(Learner, taped=True))
    old = train(cfg, tmp_path / "old")
    assert len(new.curves) == len(old.curves) == 4
    for a, b in zip(old.curves, new.curves, strict=True):
        assert a.keys() == b.keys()
        for k in a.keys() - {"steps_per_s"}:
            assert b[k] == pytest.approx(a[k], rel=1e-4, abs=1e-6), k
    wa, wb = load_checkpoint(old.last_checkpoint)["model"], load_checkpoint(new.last_checkpoint)["model"]
    assert all(torch.allclose(wa[k], wb[k], rtol=1e-4, atol=1e-6) for k in wa)
    ma, mb = (evaluate(r.best_checkpoint, cfg, tmp_path / f"e{i}").metrics for i, r in enumerate((old, new)))
    assert mb == pytest.approx(ma, rel=1e-6)


@pytest.mark.skipif("onednn" not in kernels.available(), reason="this torch has no oneDNN")
def test_a_2k_step_run_by_onednns_products_gives_the_metrics_of_torchs(data_root, tmp_path):
    """``train.matmul``: the same seed gives the same curves, weights and test metrics whichever
    library multiplies (the same products, sums in another order), within float tolerance."""
    cfg = _cfg(data_root, total_steps=2048, checkpoint_every=512, val_every=1024)
    runs = [train(cfg.model_copy(update={"train": cfg.train.model_copy(update={"matmul": m})}), tmp_path / m) for m in ("torch", "onednn")]
    for a, b in zip(*(r.curves for r in runs), strict=True):
        for k in a.keys() - {"steps_per_s"}:
            assert b[k] == pytest.approx(a[k], rel=1e-4, abs=1e-6), k
    wa, wb = (load_checkpoint(r.last_checkpoint)["model"] for r in runs)
    assert all(torch.allclose(wa[k], wb[k], rtol=1e-4, atol=1e-6) for k in wa)
    ma, mb = (evaluate(r.best_checkpoint, cfg, tmp_path / f"e{i}").metrics for i, r in enumerate(runs))
    assert mb == pytest.approx(ma, rel=1e-6)


def test_best_checkpoint_is_chosen_on_val(data_root, tmp_path):
    res = train(_cfg(data_root), tmp_path / "run")
    vals = [p for p in res.curves if "val_SR" in p]
    assert len(vals) == 2  # at 192 and at the end
    best = load_checkpoint(res.best_checkpoint)
    best_point = max(vals, key=lambda p: (p["val_SR"], p["val_SPL"]))
    assert best["extra"]["best_sr"] == best_point["val_SR"]
    assert json.loads((tmp_path / "run/curves.json").read_text()) == res.curves


def test_progress_is_reported_inside_a_chunk_and_the_log_line_ends_with_the_last_chunk(data_root, tmp_path, capsys, monkeypatch):
    """One chunk of 4 updates (the paper profile's chunk is 500k steps): the step count reaches
    ``progress`` after each update, not only at the chunk's end, and the same run as without it."""
    monkeypatch.setenv("AKGVP_PROGRESS_EVERY", "0")
    cfg = _cfg(data_root, total_steps=128, checkpoint_every=128, val_every=128)
    seen: list[int] = []
    res = train(cfg, tmp_path / "run", progress=seen.append)
    assert seen == [32, 64, 96, 128]  # 4 envs x 8-step rollouts per update
    lines = capsys.readouterr().err.strip().splitlines()
    assert "\r" not in "".join(lines) and lines[-1].startswith("[train akgvp-base seed 0] 128/128 steps") and "sr=" in lines[-1]
    again = train(cfg, tmp_path / "again")
    assert _same_state(load_checkpoint(res.last_checkpoint)["model"], load_checkpoint(again.last_checkpoint)["model"])


def test_evaluate_writes_csv_and_is_deterministic(data_root, tmp_path):
    cfg = _cfg(data_root, total_steps=64)
    res = train(cfg, tmp_path / "run")
    r1 = evaluate(res.best_checkpoint, cfg, tmp_path / "e1", record=[0, 2])
    r2 = evaluate(res.best_checkpoint, cfg, tmp_path / "e2")
    assert r1.metrics == r2.metrics and r1.csv.read_text() == r2.csv.read_text()
    lines = r1.csv.read_text().splitlines()
    assert lines[0] == "episode,scene,target,start,actions,success,L,L*,shortest_moves,final_distance"
    assert len(lines) == 1 + 4 * 3
    assert {t.extra["episode"] for t in r1.traces} == {0, 2}
    tr = r1.traces[0]
    assert len(tr.states) == len(tr.actions) + 1 and tr.probs.shape == (len(tr.actions), 6)
    assert tr.current_zone is not None and len(tr.current_zone) == len(tr.actions)
    saved = json.loads((tmp_path / "e1/metrics.json").read_text())["metrics"]
    assert saved["SR"] == r1.metrics["SR"]


def test_cli_train_and_evaluate(data_root, tmp_path, capsys):
    cfg_file = tmp_path / "run.yaml"
    cfg_file.write_text(json.dumps(_cfg(data_root, total_steps=32).model_dump(mode="json")))
    assert main(["train", str(cfg_file), "--run-dir", str(tmp_path / "r"), "--quiet"]) == 0
    assert main(["train", str(cfg_file), "--run-dir", str(tmp_path / "r")]) == 2  # refuses to overwrite
    assert main(["evaluate", "--run-dir", str(tmp_path / "r"), "--checkpoint", "last", "--episodes", "val",
                 "--record", "0,1"]) == 0
    out = capsys.readouterr().out
    assert '"SR"' in out and (tmp_path / "r/eval/val-last/episodes.csv").is_file()
    assert main(["evaluate", "--run-dir", str(tmp_path / "r"), "--record", "0,x"]) == 2
    assert "--record" in capsys.readouterr().err
    rrd = tmp_path / "r/eval/val-last/episodes.rrd"
    assert "Rerun recording" in out and rrd.stat().st_size > 0
    rerun = Path(sys.executable).parent / "rerun"
    assert subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True).returncode == 0


def test_cli_config_errors_name_file_and_field(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("train:\n  total_steps: -3\n")
    assert main(["train", str(bad), "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "train.total_steps" in err
    bad.write_text("train: {workers: 1\n")
    assert main(["train", str(bad), "--run-dir", str(tmp_path / "r")]) == 2
    assert "line" in capsys.readouterr().err


@pytest.mark.slow
def test_reward_rises_on_a_toy_scene():
    """A short training on one small toy room whose image features show the visible goals
    (as an aligned encoder would): the success rate of training episodes rises."""
    torch.manual_seed(0)
    world, builder, graphs = toy_setup(3, 2, channels=24, side=2, dim=22, informative=True)
    cfg = RunConfig.model_validate({"train": {"envs_per_worker": 16, "rollout": 10, "lr": 3e-3}})
    nav = create_navigator("akgvp-base", builder.dims, {"hidden": 64, "lstm_layers": 1, "use_gra": False, "done_gate": False})
    learner = Learner(cfg, world, builder, nav, nav, SharedAdam(nav.parameters(), lr=3e-3))
    sr, reward = [], []
    for chunk in range(11):
        s = learner.run_chunk(chunk, chunk * 1600, (chunk + 1) * 1600)
        sr.append(s["successes"] / s["episodes"])
        reward.append(s["reward"] / s["episodes"])
    assert np.mean(sr[-3:]) > 3 * np.mean(sr[:2]) + 0.1, sr
    assert np.mean(reward[-3:]) > np.mean(reward[:2]) + 0.5, reward


def test_unfrozen_encoder_trains_in_the_loop_and_evaluates(data_root, tmp_path):
    """Table III "frozen: no": the trunk's weights move with A3C, live in the checkpoint, and the
    evaluator rebuilds the same in-the-loop navigator (deterministically)."""
    from akgvp.encoders import create_encoder
    from akgvp.rl.evaluate import evaluate

    cfg = _cfg(data_root, total_steps=96, checkpoint_every=48, val_every=96)
    cfg = cfg.model_copy(update={"encoder": cfg.encoder.model_copy(update={"frozen": False})})
    res = train(cfg, tmp_path / "run")
    state = torch.load(res.best_checkpoint, weights_only=True)["model"]
    trunk = {k.removeprefix("trunk."): v for k, v in state.items() if k.startswith("trunk.")}
    fresh = create_encoder("clip-rn50", "random-init", "tiny").trunk.state_dict()
    assert trunk.keys() == fresh.keys()
    moved = [k for k in fresh if fresh[k].is_floating_point() and not torch.equal(trunk[k], fresh[k])]
    assert any(k.startswith("body.layer4") for k in moved), moved
    assert not any("running_mean" in k for k in moved)  # BatchNorm statistics stay frozen
    a = evaluate(res.best_checkpoint, cfg, tmp_path / "e1").metrics
    b = evaluate(res.best_checkpoint, cfg, tmp_path / "e2").metrics
    assert a == b


def test_best_checkpoint_holds_the_weights_of_the_best_validation(data_root, tmp_path, monkeypatch):
    """Validation is scripted (SR, SPL at 96, 192, 288, 320 steps: (.25, .1), (.75, .2), (.75, .3),
    (.5, .9)): best.pt must be the weights saved at 288 (SR tie with 192 broken by SPL), not the
    last ones (320), not the first maximum (192)."""
    import akgvp.rl.train as train_mod

    scripted = iter([(0.25, 0.1), (0.75, 0.2), (0.75, 0.3), (0.5, 0.9)])

    def fake_validate(model, cfg, val):
        sr, spl = next(scripted)
        return {"SR": sr, "SPL": spl, "DTS": 1.0}

    monkeypatch.setattr(train_mod, "_validate", fake_validate)
    weights = {}

    def keep_last(point, steps):  # last.pt is written before log() runs
        weights[steps] = load_checkpoint(tmp_path / "run/checkpoints/last.pt")["model"]

    res = train(_cfg(data_root, val_every=96), tmp_path / "run", log=keep_last)
    assert sorted(weights) == [96, 192, 288, 320]
    assert not _same_state(weights[288], weights[320]) and not _same_state(weights[192], weights[288])
    best = load_checkpoint(res.best_checkpoint)
    assert best["counters"]["steps"] == 288
    assert _same_state(best["model"], weights[288])
    assert (best["extra"]["best_sr"], best["extra"]["best_spl"]) == (0.75, 0.3)
    assert [p["val_SR"] for p in res.curves] == [0.25, 0.75, 0.75, 0.5]


@pytest.mark.slow
def test_two_workers_share_the_step_counter_and_the_model(data_root, tmp_path):
    """workers: 2 through the CLI (`akgvp train`): every update adds rollout x envs = 32 steps to
    the shared counter (under its lock), so the run ends at updates x 32 steps, at or past each
    chunk's target by at most one update of the other worker (a worker starts an update only
    while the count it last saw is below the target); every update of either worker steps the
    shared Adam once, so its step count equals the updates summed over both workers."""
    cfg = _cfg(data_root, workers=2, total_steps=320, checkpoint_every=128, val_every=320)
    cfg_file = tmp_path / "run.yaml"
    cfg_file.write_text(json.dumps(cfg.model_dump(mode="json")))
    assert main(["train", str(cfg_file), "--run-dir", str(tmp_path / "run"), "--quiet"]) == 0
    logged = [int(p["steps"]) for p in json.loads((tmp_path / "run/curves.json").read_text())]
    n = cfg.train.rollout * cfg.train.envs_per_worker
    ck = load_checkpoint(tmp_path / "run/checkpoints/last.pt")
    c = ck["counters"]
    assert c["steps"] == logged[-1] == c["updates"] * n
    assert cfg.train.total_steps <= c["steps"] <= cfg.train.total_steps + n
    start = 0
    for steps in logged:  # each chunk reaches its target, overshooting by at most one update
        target = min((start // 128 + 1) * 128, cfg.train.total_steps)
        assert target <= steps <= target + n, logged
        start = steps
    adam_steps = max(int(st["step"]) for st in ck["optimizer"]["state"].values())
    # Hogwild: two workers may race on the shared step tensor's increment (rare): allow one loss
    assert c["updates"] - 1 <= adam_steps <= c["updates"], (adam_steps, c)


def test_same_seed_twice_gives_the_same_run_on_the_cpu_device_path(data_root, tmp_path, monkeypatch):
    """``train.device: cpu`` goes through the same device moves a GPU run makes (counted), and
    the same seed twice gives identical weights, curves and evaluation metrics."""
    import akgvp.rl.a3c as a3c
    import akgvp.rl.evaluate as ev

    moved = {"train": 0, "eval": 0}

    def spy(key, real):
        def to_device(obs, device):
            moved[key] += 1
            assert device == torch.device("cpu")
            return real(obs, device)
        return to_device

    monkeypatch.setattr(a3c, "to_device", spy("train", a3c.to_device))
    monkeypatch.setattr(ev, "to_device", spy("eval", ev.to_device))
    cfg = _cfg(data_root, total_steps=64, device="cpu")
    runs = [train(cfg, tmp_path / f"r{i}") for i in range(2)]
    assert moved["train"] == 2 * 64 // (4 * 8) * (8 + 1)  # 2 runs: every rollout step + the bootstrap
    a, b = (load_checkpoint(r.last_checkpoint) for r in runs)
    timeless = [[{k: v for k, v in p.items() if k != "steps_per_s"} for p in r.curves] for r in runs]
    assert _same_state(a["model"], b["model"]) and timeless[0] == timeless[1]
    m1, m2 = (evaluate(r.best_checkpoint, cfg, tmp_path / f"e{i}").metrics for i, r in enumerate(runs))
    assert m1 == m2 and moved["eval"] > 0
    # the device is not part of a run's identity: the run resumes under device auto
    assert train(cfg.model_copy(update={"train": cfg.train.model_copy(update={"device": "auto"})}), tmp_path / "r0").steps == runs[0].steps


def test_device_option_is_checked(monkeypatch):
    from akgvp.errors import InputError
    from akgvp.rl.device import resolve_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu") == resolve_device("cpu")
    with pytest.raises(InputError, match="train.device"):
        resolve_device("cuda:1")
    with pytest.raises(Exception, match="train.device"):
        RunConfig.model_validate({"train": {"device": "gpu"}})
