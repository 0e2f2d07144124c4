"""Rerun recordings, the comparison mode, failure detection and Figure 3."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).parent))

from toys import toy_scene  # noqa: E402

from akgvp.constants import ACTIONS, CATEGORIES  # noqa: E402
from akgvp.envs.trace import EpisodeTrace  # noqa: E402
from akgvp.viz.compare import EpisodeGroup, write_comparison  # noqa: E402
from akgvp.viz.failures import FailureRules, detect_failures  # noqa: E402
from akgvp.viz.figure3 import render_figure3, write_figure3  # noqa: E402
from akgvp.viz.record import EpisodeContext, RecordItem, entity_root, write_recording  # noqa: E402
from akgvp.viz.scenemap import minimal_map  # noqa: E402
from akgvp.viz.zones import nearest_nodes, position_zones, zone_layout  # noqa: E402

RERUN = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
A = {name: i for i, name in enumerate(ACTIONS)}


def smooth_frames(n: int, size: int) -> np.ndarray:
    """Frames like a renderer's (smooth shading, a little noise), not white noise, so JPEG sizes are realistic."""
    g = np.random.default_rng(1)
    yy, xx = np.mgrid[0:size, 0:size] / size
    base = np.stack([xx, yy, 1 - xx * yy], -1) * 200
    tint = g.uniform(0, 55, (n, 1, 1, 3))
    return (base[None] + tint + g.normal(0, 3, (n, size, size, 3))).clip(0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def scene():
    sc = toy_scene(width=5, depth=4, image=8)
    sc.frames = smooth_frames(sc.n_states, 96)
    return sc


def make_trace(scene, actions, label="nav", start=0, target="Fridge", zones=True) -> EpisodeTrace:
    states = [start]
    for a in actions:
        states.append(states[-1] if a == A["Done"] else int(scene.transitions[states[-1], a]))
    t = len(actions)
    probs = np.full((t, 6), 0.05)
    probs[np.arange(t), actions] = 0.75
    success = bool(actions) and actions[-1] == A["Done"] and bool(scene.category_visible[states[-1], CATEGORIES.index(target)])
    rewards = np.full(t, -0.01)
    if success:
        rewards[-1] = 5.0
    zc = np.array([int(scene.positions[s // 16][0] > 1.0) for s in states[:-1]]) if zones else None
    return EpisodeTrace(scene.name, target, states, list(actions), probs, np.linspace(0.1, 0.9, t), rewards, success, label,
                        current_zone=zc, subgoal_zone=None if zc is None else np.ones(t, int), target_zone=1 if zones else None)


@pytest.fixture(scope="module")
def context(scene):
    smap = minimal_map(scene)
    zones = (np.asarray(scene.positions)[:, 0] > 1.0).astype(np.int64)
    return EpisodeContext(scene, smap, zone_layout(scene, smap, zones, np.array([[1.0, 0.3], [0.3, 1.0]], np.float32)))


SUCCESS = [A["RotateRight"], A["RotateRight"]] + [A["MoveAhead"]] * 4 + [A["Done"]]
SPIN = [A["RotateLeft"]] * 9 + [A["Done"]]
STUCK = [A["MoveAhead"]] * 6 + [A["LookDown"], A["MoveAhead"]]


def rrd_print(path: Path) -> str:
    out = subprocess.run([RERUN, "rrd", "print", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout + out.stderr


def test_failures_detected_from_the_trace(scene):
    assert detect_failures(make_trace(scene, SUCCESS)) == []
    spin = detect_failures(make_trace(scene, SPIN))
    assert [f.kind for f in spin] == ["spinning", "premature-stop"] and spin[0].step == 7
    stuck = detect_failures(make_trace(scene, STUCK))
    assert [f.kind for f in stuck] == ["stuck", "timeout"]
    assert stuck[0].step == 5  # 3 moves succeed (depth 4), the 3rd failed one is action 5
    assert [f.kind for f in detect_failures(make_trace(scene, SPIN), FailureRules(spin_rotations=10))] == ["premature-stop"]
    bad = make_trace(scene, SUCCESS)
    bad.states = bad.states[:-1]
    with pytest.raises(ValueError, match="T\\+1"):
        detect_failures(bad)


def test_recording_verifies_and_has_the_entity_paths(tmp_path, scene, context):
    tr = make_trace(scene, SUCCESS, "akgvp-base")
    stats = write_recording(tmp_path / "ep.rrd", [RecordItem(3, "akgvp-base", tr, context)])
    assert stats.steps == len(SUCCESS) + 1 and stats.bytes == (tmp_path / "ep.rrd").stat().st_size
    ok = subprocess.run([RERUN, "rrd", "verify", str(stats.path)], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    text = rrd_print(stats.path)
    root = "/" + entity_root(3, "akgvp-base")
    for sub in ("episode", "map/image", "map/zones", "map/graph/nodes", "map/graph/edges", "map/graph/current",
                "map/graph/subgoal", "map/graph/target", "map/objects", "map/target", "map/start", "map/trajectory",
                "map/agent", "map/end", "camera/rgb", "policy/probs", "policy/action", "scalars/value", "scalars/reward",
                "policy/histogram/bars", "policy/histogram/values", "policy/histogram/actions", "map/labels/target",
                "map/labels/start", "map/labels/end", "map/labels/zones"):
        assert f"{root}/{sub} " in text, sub
    assert f"{root}/map/failures " not in text  # a clean success has no failure marks
    assert "EncodedImage:blob" in text and "SeriesLines:names" in text and "Scalars:scalars" in text
    assert [p.name for p in tmp_path.iterdir()] == ["ep.rrd"]  # no temporary file left behind


def test_histogram_bars_are_the_mean_probabilities_so_far_and_the_tick_is_now():
    from akgvp.viz.record import ACTION_COLORS, HIST_BAR, HIST_H, HIST_SLOT, histogram_image

    probs = np.array([[0.5, 0.1, 0.1, 0.1, 0.1, 0.1], [0.1, 0.1, 0.1, 0.1, 0.1, 0.5]])
    img = histogram_image(probs, 1)  # means 0.3 / 0.1 ... / 0.3; at step 1: 0.1 ... 0.5
    assert img.shape == (int(HIST_H), int(HIST_SLOT) * 6, 4)
    for i in (0, 5):  # the tick lies below (action 0) and above (action 5) its bar's top
        column = img[:, int(HIST_SLOT * (i + 0.5))]
        coloured = np.flatnonzero((column[:, :3] == ACTION_COLORS[i]).all(1))
        black = np.flatnonzero((column[:, :3] == 0).all(1))
        assert abs(coloured.min() - HIST_H * (1 - 0.3)) <= 1 and coloured.max() == HIST_H - 1, i
        assert abs(black.mean() - HIST_H * (1 - probs[1, i])) <= 2, i
    assert (img[:, : int((HIST_SLOT - HIST_BAR) / 2) - 1, :3] == 250).all()  # gaps between bars: the panel

    def bar(im):
        return int((im[:, int(HIST_SLOT / 2), :3] == ACTION_COLORS[0]).all(1).sum())

    assert bar(histogram_image(probs, 0)) > bar(img)  # action 0: mean 0.5 at step 0, 0.3 at step 1


def test_no_two_map_labels_overlap_at_any_step_even_for_an_agent_that_never_moves(scene, context):
    """An agent that turns in place until it times out: start, failure marks, end and the target
    all sit on one cell (the viewer once drew 'failure / start / timeout' on top of each other)."""
    from akgvp.viz.failures import detect_failures
    from akgvp.viz.maplabels import display_scale, label_box, overlap
    from akgvp.viz.record import map_labels

    stay = [A["RotateLeft"]] * 9 + [A["LookDown"]] * 3
    item = RecordItem(0, "x", make_trace(scene, stay, start=0), context)
    failures = detect_failures(item.trace)
    assert {f.kind for f in failures} == {"spinning", "timeout"}
    placed, scale = map_labels(item, failures), display_scale(context.smap.image.shape)
    groups = {lab.group for lab, _ in placed}
    assert {"target", "start", "end", "failures", "zones"} <= groups, groups
    for t in range(len(stay) + 1):
        shown = [label_box(lab.text, c, scale) for lab, c in placed if lab.step is None or lab.step <= t]
        assert not any(overlap(a, b) for i, a in enumerate(shown) for b in shown[i + 1:]), t
    assert not any(lab.text == "Fridge" for lab, _ in placed)  # the target's category is its "target: Fridge" label


def test_frames_are_jpeg_and_the_size_stays_small(tmp_path, scene, context):
    long = SPIN + [A["RotateRight"]] * 20
    tr = make_trace(scene, long[:-1] + [A["Done"]], zones=False)
    stats = write_recording(tmp_path / "long.rrd", [RecordItem(0, "x", tr, EpisodeContext(scene, context.smap))], jpeg_quality=75)
    raw = scene.frames[0].nbytes
    assert stats.frame_bytes / stats.steps < raw / 4  # 96x96 RGB = 27 kB raw
    assert stats.bytes_per_step < raw
    assert "map/failures" in rrd_print(stats.path)


def test_comparison_puts_navigators_side_by_side(tmp_path, scene, context):
    group = EpisodeGroup(5, context, {"akgvp-ci": make_trace(scene, SUCCESS), "l-stde": make_trace(scene, SPIN),
                                      "hoz": make_trace(scene, STUCK, zones=False)}, zones={"hoz": None})
    stats = write_comparison(tmp_path / "cmp.rrd", [group])
    text = rrd_print(stats.path)
    for label in group.traces:
        assert f"/ep0005/{label}/camera/rgb " in text and f"/ep0005/{label}/map/trajectory " in text
    assert "/ep0005/l-stde/map/failures " in text and "/ep0005/hoz/map/graph/current " not in text
    assert "/ep0005/akgvp-ci/map/zones " in text and "/ep0005/hoz/map/zones " not in text  # per-run graphs
    assert "ContainerBlueprint" in text  # the side-by-side layout is stored with the recording
    moved = make_trace(scene, SUCCESS, start=16)
    with pytest.raises(ValueError, match="disagree"):
        EpisodeGroup(5, context, {"a": make_trace(scene, SUCCESS), "b": moved}).check()


def test_trace_that_does_not_fit_the_scene_is_refused(tmp_path, scene, context):
    tr = make_trace(scene, SUCCESS)
    tr.probs = tr.probs[:, :5]
    with pytest.raises(ValueError, match="probs"):
        write_recording(tmp_path / "x.rrd", [RecordItem(0, "x", tr, context)])
    assert not (tmp_path / "x.rrd").exists() and list(tmp_path.iterdir()) == []


def test_zones_are_nearest_nodes_of_eq1_features(scene):
    feats = np.random.default_rng(0).normal(size=(22, 8)).astype(np.float32)
    nodes = np.stack([feats[CATEGORIES.index("Fridge")], feats[CATEGORIES.index("Sink")]])
    z = position_zones(scene, nodes, feats)
    xz = np.asarray(scene.positions)
    fridge_col = np.isclose(xz[:, 0], xz[:, 0].max())
    assert (z[fridge_col] == 0).all()  # the Fridge is seen from the last column
    assert z[0] == 1  # the Sink is seen from (0, 0)
    assert set(np.unique(z)) == {0, 1}
    assert (nearest_nodes(nodes + 0.01, nodes) == [0, 1]).all()
    layout = zone_layout(scene, minimal_map(scene), z, np.eye(2, dtype=np.float32))
    assert layout.centers.shape == (2, 2) and np.isfinite(layout.centers).all()


def test_figure3_png(tmp_path, scene, context):
    labels = ["AKGVP-CI", "AKGVP-Base", "L-sTDE", "HOZ"]
    runs = [SUCCESS, [A["RotateRight"]] * 2 + [A["MoveAhead"]] * 2 + [A["Done"]], SPIN, STUCK]
    groups = [EpisodeGroup(e, context, {lab: make_trace(scene, acts, lab) for lab, acts in zip(labels, runs, strict=True)})
              for e in (0, 3)]
    path = write_figure3(tmp_path / "reports" / "figure3.png", groups, labels, dpi=80)
    img = Image.open(path)
    assert img.format == "PNG" and img.width > 600 and img.height > 400
    arr = np.asarray(img.convert("RGB")).reshape(-1, 3)
    assert (arr == [255, 255, 255]).all(1).mean() < 0.9  # something was drawn
    one = Image.open(io.BytesIO(render_figure3(groups[:1], labels[:2], dpi=80)))
    assert one.height < img.height and one.width < img.width
    with pytest.raises(ValueError, match="no trace"):
        render_figure3(groups, labels + ["Random"])


def test_cli_errors_are_one_line_and_exit_2(tmp_path, capsys):
    from akgvp.cli import main

    assert main(["viz", str(tmp_path / "nope"), "--episodes", "0"]) == 2
    assert "RUN_OR_CHECKPOINT" in capsys.readouterr().err
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    assert main(["viz", str(run), "--episodes", "0"]) == 2
    assert "checkpoint" in capsys.readouterr().err
    (run / "checkpoints" / "best.pt").write_bytes(b"")
    assert main(["figure3", str(run), "--episodes", "0"]) == 2
    assert "config" in capsys.readouterr().err
    (run / "config.json").write_text('{"navigator": {"name": "hoz"}, "seed": "x"}')
    assert main(["viz", str(run), "--episodes", "0"]) == 2
    assert "seed" in capsys.readouterr().err
    for bad in (["--episodes", "-1"], ["--episodes", "1", "--jpeg-quality", "0"]):  # refused by the parser: usage errors
        with pytest.raises(SystemExit) as usage:
            main(["viz", str(run), *bad])
        assert usage.value.code == 2 and "expected an integer greater than or equal to" in capsys.readouterr().err


def test_run_folder_resolves_to_best_checkpoint_and_config(tmp_path):
    from akgvp.viz.cli import _resolve

    for name in ("a", "b"):
        (tmp_path / name / "checkpoints").mkdir(parents=True)
        (tmp_path / name / "checkpoints" / "last.pt").write_bytes(b"")
        (tmp_path / name / "checkpoints" / "best.pt").write_bytes(b"")
        (tmp_path / name / "config.json").write_text('{"navigator": {"name": "hoz"}, "profile": "tiny"}')
    runs = _resolve([str(tmp_path / "a"), str(tmp_path / "b" / "checkpoints" / "last.pt")], None, None)
    assert [r.checkpoint.name for r in runs] == ["best.pt", "last.pt"]
    assert [r.label for r in runs] == ["hoz", "hoz-2"] and runs[1].cfg.profile == "tiny"


def test_record_traces_of_an_evaluation_opens_the_run_world(tmp_path, scene):
    from akgvp.paths import world_paths
    from akgvp.rl.config import RunConfig
    from akgvp.scenes.contract import write_scene
    from akgvp.viz.runs import record_traces

    cfg = RunConfig(profile="tiny", data_root=str(tmp_path / "data"), navigator={"name": "random"},
                    encoder={"weights": "random-init"})
    write_scene(world_paths("synthetic", "tiny", cfg.data_root).scene(scene.name), scene)
    traces = [make_trace(scene, SUCCESS, "random", zones=False), make_trace(scene, SPIN, "random", start=32, zones=False)]
    for i, tr in zip((4, 9), traces, strict=True):
        tr.extra["episode"] = i
    stats = record_traces(cfg, traces, tmp_path / "eval" / "episodes.rrd")
    text = rrd_print(stats.path)
    assert "/ep0004/random/camera/rgb " in text and "/ep0009/random/map/failures " in text
    assert "/ep0004/random/map/zones " not in text  # no graph built for this world: no zones


def test_a_runs_recording_draws_on_the_world_its_evaluation_stepped(tmp_path, scene):
    """After evaluation the recording reuses the evaluation's world: no scene of the run is on disk
    here, so opening the world again would fail."""
    from akgvp.harness.recordings import evaluate_recorded
    from akgvp.rl.config import RunConfig
    from akgvp.rl.evaluate import EvalResult
    from akgvp.scenes.world import World

    cfg = RunConfig(profile="tiny", data_root=str(tmp_path / "data"), navigator={"name": "random"},
                    encoder={"weights": "random-init"})
    trace = make_trace(scene, SUCCESS, "random", zones=False)
    trace.extra["episode"] = 4

    def evaluate(checkpoint, cfg, out_dir, record):
        return EvalResult({"SR": 1.0}, None, [trace], world=World([scene]))

    evaluate_recorded(evaluate, tmp_path / "best.pt", cfg, tmp_path / "eval")
    (rrd,) = (tmp_path / "eval" / "rerun").glob("*.rrd")
    assert "/ep0004/random/camera/rgb " in rrd_print(rrd)


def test_traces_from_the_real_evaluation_loop_record_side_by_side(tmp_path):
    """Traces as akgvp.rl.evaluate.run_episodes makes them (graph navigator with zones, and random)."""
    import torch

    from akgvp.constants import ROOM_TYPES
    from akgvp.envs.episodes import Episode
    from akgvp.graph.artifact import KnowledgeGraph
    from akgvp.graph.observe import view_features
    from akgvp.policy.base import create_navigator
    from akgvp.rl.config import EvalConfig
    from akgvp.rl.evaluate import run_episodes
    from akgvp.rl.sensors import ObservationBuilder
    from akgvp.scenes.world import World

    class Store:  # the FeatureStore interface: random image maps and object features
        def __init__(self, n: int, g: np.random.Generator):
            self.images = g.random((n, 16, 7, 7)).astype(np.float16)
            self.object_features = g.standard_normal((22, 24)).astype(np.float32)
            self.image_shape = (16, 7, 7)

        def gather(self, states):
            return self.images[np.asarray(states)]

    torch.set_num_threads(1)
    torch.manual_seed(0)
    g = np.random.default_rng(0)
    sc = toy_scene(width=5, depth=4, image=32)
    world = World([sc])
    store = Store(world.n_states, g)
    builder = ObservationBuilder(world, store, view_features(world, store.object_features))
    edges = np.full((4, 4), 0.4, np.float32) + 0.6 * np.eye(4, dtype=np.float32)
    graphs = {rt: KnowledgeGraph(rt, g.standard_normal((4, 24)).astype(np.float32), edges) for rt in ROOM_TYPES}
    eps = [Episode(sc.name, "Fridge", s, int(sc.distances[s, CATEGORIES.index("Fridge")])) for s in (0, 20, 33)]
    traces = {}
    for name in ("akgvp-base", "random"):
        nav = create_navigator(name, builder.dims, {}, graphs=graphs)
        _, tr = run_episodes(nav, world, builder, eps, EvalConfig(max_steps=15, batch=3), seed=0, record=[1, 2], navigator=name)
        traces[name] = {t.extra["episode"]: t for t in tr}
    assert traces["akgvp-base"][1].current_zone is not None and traces["random"][1].current_zone is None
    smap = minimal_map(sc)
    kg = graphs[sc.room_type]
    layout = zone_layout(sc, smap, position_zones(sc, kg.nodes, builder.object_features.numpy()), kg.edges)
    ctx = EpisodeContext(sc, smap, layout)
    groups = [EpisodeGroup(e, ctx, {n: traces[n][e] for n in traces}) for e in (1, 2)]
    text = rrd_print(write_comparison(tmp_path / "eval.rrd", groups).path)
    for e in (1, 2):
        assert f"/ep{e:04d}/akgvp-base/map/graph/current " in text and f"/ep{e:04d}/random/policy/probs " in text
    assert write_figure3(tmp_path / "f3.png", groups, dpi=60).stat().st_size > 10_000


def test_map_transform_matches_the_scene_renderer(scene):
    from akgvp.scenes.topdown import render_topdown
    from akgvp.viz.scenemap import scene_map

    smap = scene_map(scene)
    image, tf = render_topdown(scene, labels=False)
    assert smap.image.shape == image.shape
    xz = np.asarray(scene.positions)
    np.testing.assert_allclose(smap.to_pixel(xz), tf.to_pixel(xz), atol=1e-3)
    px = smap.to_pixel(xz)
    assert (px >= 0).all() and (px[:, 0] < image.shape[1]).all() and (px[:, 1] < image.shape[0]).all()
    assert smap.to_pixel([[0.0, 1.0]])[0, 1] < smap.to_pixel([[0.0, 0.0]])[0, 1]  # +z is up


@pytest.mark.slow
def test_viz_and_figure3_commands_on_the_tiny_world(request, tmp_path, capsys):
    """End to end through ``akgvp viz`` / ``akgvp figure3`` once conftest provides ``tiny_world_root``
    (synthetic scenes + features): untrained runs, evaluated on the fixed test list and recorded."""
    try:
        root = Path(request.getfixturevalue("tiny_world_root"))
    except pytest.FixtureLookupError:
        pytest.skip("tiny_world_root fixture not available yet")
    import torch

    from akgvp.cli import main
    from akgvp.rl.checkpoint import save_checkpoint
    from akgvp.rl.config import RunConfig
    from akgvp.rl.context import open_training, run_paths

    torch.set_num_threads(1)
    if not any((root / "synthetic" / "tiny" / "features").glob("*@random-init/manifest.json")):
        assert main(["features", "build", "--profile", "tiny", "--data-root", str(root), "--encoder", "clip-rn50",
                     "--weights", "random-init", "--threads", "1"]) == 0
    runs = []
    for name, options in (("random", {}), ("akgvp-base", {"use_gra": False})):
        cfg = RunConfig(profile="tiny", data_root=str(root), encoder={"weights": "random-init"},
                        navigator={"name": name, "options": options},
                        eval={"max_steps": 12, "max_steps_living_room": 12})
        if not (run_paths(cfg).episodes / "test.json").is_file():
            assert main(["episodes", "build", "--profile", "tiny", "--data-root", str(root)]) == 0
        run = tmp_path / name
        save_checkpoint(run / "checkpoints" / "best.pt", model=open_training(cfg).make_navigator(), optimizer=None, counters={"steps": 0})
        (run / "config.json").write_text(cfg.model_dump_json())
        runs.append(str(run))
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    run_id = client.create_run(client.create_experiment("viz", artifact_location=str(tmp_path / "art"))).info.run_id
    assert main(["viz", runs[0], "--episodes", "0", "2", "--compare", runs[1], "--mlflow-run", run_id, "--tracking-uri", uri]) == 0
    rrd = tmp_path / "random" / "eval" / "rerun" / "test-ep0-2.rrd"
    assert [a.path for a in client.list_artifacts(run_id, "rerun")] == ["rerun/test-ep0-2.rrd"]
    text = rrd_print(rrd)
    assert "/ep0002/random/camera/rgb " in text and "/ep0002/akgvp-base/policy/probs " in text
    assert "bytes/step" in capsys.readouterr().out
    out = tmp_path / "reports" / "figure3.png"
    assert main(["figure3", *runs, "--episodes", "1", "--labels", "Random", "AKGVP (no graph)", "--out", str(out), "--dpi", "60"]) == 0
    assert Image.open(out).format == "PNG"
