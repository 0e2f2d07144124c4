"""The AI2-THOR collector on a controller double returning real ``ai2thor.server.Event`` objects.

The double replays recorded metadata dicts (agent pose, objects with visibility, actionReturn of
GetReachablePositions, lastActionSuccess) for a small grid; the Unity build is never needed.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from ai2thor.server import Event

import akgvp.cli
import akgvp.scenes.cli
from akgvp.cli import main
from akgvp.constants import CATEGORY_INDEX, HORIZONS, ROTATIONS
from akgvp.errors import InputError
from akgvp.scenes.contract import load_scene
from akgvp.scenes.grid import build_transitions, shortest_distances
from akgvp.scenes.thor import ThorSettings, collect, load_settings, make_controller

W, H = 8, 6
#: GetReachablePositions of the recording: a 3 x 2 grid at 0.25 m, one near-duplicate point
#: (snapped away), and (0.50, 0.25) where teleports fail (so it is dropped).
REACHABLE = [
    {"x": 0.0, "y": 0.9, "z": 0.0}, {"x": 0.25, "y": 0.9, "z": 0.0}, {"x": 0.5, "y": 0.9, "z": 0.0},
    {"x": 0.0, "y": 0.9, "z": 0.25}, {"x": 0.25, "y": 0.9, "z": 0.25}, {"x": 0.2501, "y": 0.9, "z": 0.0},
    {"x": 0.5, "y": 0.9, "z": 0.25},
]
BROKEN = (0.5, 0.25)
OBJECTS = [  # (objectId, objectType, position, size)
    ("Fridge|+01.50|+00.90|+00.00", "Fridge", (1.5, 0.9, 0.0), (0.7, 1.8, 0.7)),
    ("Mug|+00.00|+00.90|+00.90", "Mug", (0.0, 0.9, 0.9), (0.1, 0.1, 0.1)),
    ("Sink|+00.00|+00.80|+01.20", "Sink", (0.0, 0.8, 1.2), (0.6, 0.3, 0.5)),
]


def _sees(x: float, z: float, rotation: int, horizon: int, obj) -> bool:
    """The recording's visibility: within 1.5 m and 50 deg of the heading; low objects only at 30."""
    ox, oy, oz = obj[2]
    dist = math.hypot(ox - x, oz - z)
    bearing = math.degrees(math.atan2(ox - x, oz - z)) % 360
    off = min(abs(bearing - rotation), 360 - abs(bearing - rotation))
    return dist <= 1.5 and off <= 50 and (horizon == 0 or oy < 0.85 or dist > 0.5)


def _meta(x, z, rotation, horizon, action="TeleportFull", success=True) -> dict:
    return {
        "screenWidth": W, "screenHeight": H, "lastAction": action, "lastActionSuccess": success,
        "errorMessage": "" if success else "Teleport failed: collision", "actionReturn": None,
        "sceneName": "FloorPlan1",
        "agent": {"position": {"x": x, "y": 0.9, "z": z}, "rotation": {"x": 0.0, "y": float(rotation), "z": 0.0},
                  "cameraHorizon": float(horizon)},
        "objects": [
            {"objectId": oid, "objectType": t, "position": dict(zip("xyz", pos, strict=True)),
             "visible": _sees(x, z, rotation, horizon, (oid, t, pos)), "distance": math.hypot(pos[0] - x, pos[2] - z),
             "axisAlignedBoundingBox": {"size": dict(zip("xyz", size, strict=True)), "center": dict(zip("xyz", pos, strict=True))}}
            for oid, t, pos, size in OBJECTS
        ],
    }


def _frame(x, z, rotation, horizon) -> np.ndarray:
    """The recorded RGB frame of a pose (H, W, 3) uint8."""
    return np.full((H, W, 3), (int(x * 400), rotation // 45 * 30, horizon * 4), dtype=np.uint8)


#: The recording: every good pose -> its metadata dict.
RECORDING = {(p["x"], p["z"], r, h): _meta(p["x"], p["z"], r, h)
             for p in REACHABLE[:5] for r in ROTATIONS for h in HORIZONS}


class RecordedThor:
    """Controller double: ``reset``/``step``/``stop`` answering with real Event objects."""

    def __init__(self):
        self.steps = 0
        self.stopped = False
        self.pose = (0.0, 0.0, 0, 0)

    def _event(self, meta: dict, frame: np.ndarray) -> Event:
        ev = Event(meta)
        ev.add_image(np.ascontiguousarray(np.flipud(frame)).tobytes())  # Unity sends rows bottom-up
        return ev

    def reset(self, scene: str, **kw) -> Event:
        assert scene == "FloorPlan1"
        return self._event(_meta(0.0, 0.0, 0, 0, "Initialize"), _frame(0.0, 0.0, 0, 0))

    def step(self, action: str, **kw) -> Event:
        self.steps += 1
        if action == "GetReachablePositions":
            meta = _meta(*self.pose, action)
            meta["actionReturn"] = copy.deepcopy(REACHABLE)
            return self._event(meta, _frame(*self.pose))
        assert action == "TeleportFull" and kw["standing"] is True
        pose = (round(kw["position"]["x"], 2), round(kw["position"]["z"], 2), int(kw["rotation"]["y"]), int(kw["horizon"]))
        if pose not in RECORDING:
            return self._event(_meta(*self.pose, action, success=False), _frame(*self.pose))
        self.pose = pose
        return self._event(copy.deepcopy(RECORDING[pose]), _frame(*pose))

    def stop(self) -> None:
        self.stopped = True


SETTINGS = ThorSettings(width=W, height=H, platform="auto")


def test_collect_runs_the_whole_path_on_recorded_events(tmp_path):
    doubles: list[RecordedThor] = []
    collect(SETTINGS, ["FloorPlan1"], tmp_path, controller=lambda s: doubles.append(RecordedThor()) or doubles[-1],
            progress=False)
    scene = load_scene(tmp_path / "FloorPlan1", verify=True)
    assert doubles[0].stopped and scene.source == "thor" and scene.room_type == "kitchen"
    expected_xz = [(0.0, 0.0), (0.0, 0.25), (0.25, 0.0), (0.25, 0.25), (0.5, 0.0)]
    assert scene.positions.tolist() == [list(p) for p in expected_xz]
    assert scene.extra["thor"]["dropped_positions"] == [list(BROKEN)]
    assert [o.category for o in scene.objects] == ["Fridge", "Sink"]  # Mug is not a goal category
    assert scene.objects[0].size == (0.7, 1.8, 0.7) and scene.objects[1].position == (0.0, 0.8, 1.2)
    np.testing.assert_array_equal(scene.transitions, build_transitions(scene.positions, 0.25))
    mask = np.zeros((scene.n_states, 22), dtype=bool)
    for s in range(scene.n_states):
        x, z, r, h = scene.pose(s)
        seen = {OBJECTS[i][0] for i in (0, 2) if _sees(x, z, r, h, OBJECTS[i])}
        assert {scene.objects[o].id for o in scene.visible(s)} == seen, scene.key(s)
        for o in seen:
            mask[s, CATEGORY_INDEX[o.split("|")[0]]] = True
        np.testing.assert_array_equal(scene.frames[s], _frame(x, z, r, h))
    assert mask[:, CATEGORY_INDEX["Sink"]].any() and mask[:, CATEGORY_INDEX["Fridge"]].any()
    np.testing.assert_array_equal(scene.distances, shortest_distances(scene.transitions, mask))


def test_collection_resumes_per_scene(tmp_path):
    collect(SETTINGS, ["FloorPlan1"], tmp_path, controller=RecordedThor(), progress=False)

    def never(_settings):
        raise AssertionError("a collected scene must not start the simulator again")

    assert collect(SETTINGS, ["FloorPlan1"], tmp_path, controller=never, progress=False) == [tmp_path / "FloorPlan1"]
    other = SETTINGS.model_copy(update={"fov": 100.0})
    with pytest.raises(InputError, match="--force"):
        collect(other, ["FloorPlan1"], tmp_path, controller=never, progress=False)
    double = RecordedThor()
    collect(other, ["FloorPlan1"], tmp_path, controller=double, force=True, progress=False)
    assert double.steps > 0 and load_scene(tmp_path / "FloorPlan1").fov == 100.0


def test_bad_scene_name_fails_before_the_simulator_starts(tmp_path):
    with pytest.raises(InputError, match="FloorPlan"):
        collect(SETTINGS, ["Kitchen7"], tmp_path, controller=RecordedThor(), progress=False)


def test_real_controller_start_failure_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="local_executable_path: expected an AI2-THOR Unity build"):
        make_controller(ThorSettings(local_executable_path=str(tmp_path / "thor-build")))
    # A file that is no Unity build: the real ai2thor Controller start fails, offline, within seconds.
    settings = ThorSettings(local_executable_path="/bin/false", start_timeout=10, server_timeout=5)
    with pytest.raises(InputError) as err:
        make_controller(settings)
    assert "AI2-THOR controller: expected a runnable AI2-THOR build" in str(err.value)
    assert "CloudRendering" in str(err.value) and "\n" not in str(err.value)


def test_cli_collect_reports_a_missing_build_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(akgvp.cli, "COMMAND_MODULES", ("akgvp.scenes.cli",))  # only the scene commands
    monkeypatch.setattr(akgvp.scenes.cli, "SCENE_COMMAND_MODULES", ("akgvp.scenes.thor.commands",))
    code = main(["scenes", "collect", "--backend", "thor", "--scenes", "FloorPlan1", "--data-root", str(tmp_path),
                 "--local-executable-path", str(tmp_path / "missing")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "Unity build" in err


def test_settings_yaml_names_a_wrong_field(tmp_path):
    f = tmp_path / "thor.yaml"
    f.write_text("grid_size: 0.25\nresolution: 300\n")
    with pytest.raises(InputError, match="resolution"):
        load_settings(f)
    f.write_text("grid_size: -1\n")
    with pytest.raises(InputError, match="grid_size"):
        load_settings(f)
    assert load_settings(None, width=300).width == 300
