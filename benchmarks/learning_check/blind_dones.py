"""Why episodes end by a Done that fails: replays each test episode of a runs folder (the start
state and the actions of its ``eval/episodes.csv``) to its last state and prints, per row and
seed, the share of episodes that end by a failed Done, the share of those where the learned
detector reported the target there (a false report opened the gate), and, over all rows, how far
those states are from the nearest instance of the target (metres) and from success (actions).

    python benchmarks/learning_check/blind_dones.py runs/budget/runs/main --data-root DATA
    python benchmarks/learning_check/blind_dones.py RUNS --csv episodes-argmax.csv   # the argmax reading

``--detector-weights`` must be the file the runs read (default: the world's
``pretrained/detector.pt``); its stamp and threshold rule are printed first.
"""

from __future__ import annotations

import argparse
import csv
from collections import Counter
from pathlib import Path

import numpy as np

from akgvp.constants import ACTIONS, CATEGORIES

DONE = ACTIONS.index("Done")
#: Columns of an ``eval/episodes.csv`` this script reads.
COLUMNS = ("scene", "target", "start", "actions", "success")


def last_state(scene, start: int, actions: list[int]) -> int:
    """The local state an episode of ``scene`` ends in: its moving actions applied from ``start``."""
    s = start
    for a in actions:
        if a != DONE:
            s = int(scene.transitions[s, a])
    return s


def count(f: Path, base: Path, det, scenes: dict, metres: Counter, moves: Counter) -> tuple[int, int, int]:
    """``(episodes, failed Dones, of them at a false report)`` of one episodes file; adds each false
    report's distance to ``metres`` and ``moves``; ``scenes`` caches (scene, reports) by name."""
    from akgvp.scenes.world import open_scene

    n = failed = reported = 0
    rows = csv.DictReader(f.open())
    missing = [c for c in COLUMNS if c not in (rows.fieldnames or [])]
    if missing:
        raise SystemExit(f"blind_dones.py: {f}: columns {', '.join(missing)}: expected an episodes file written by "
                         f"`akgvp run` ({', '.join(COLUMNS)}, ...)")
    for r in rows:
        n += 1
        acts = [int(x) for x in r["actions"].split()]
        if not acts or acts[-1] != DONE or r["success"] == "1":
            continue
        failed += 1
        if r["scene"] not in scenes:
            scene = open_scene(base / "scenes" / r["scene"])
            scenes[r["scene"]] = (scene, det(scene))
        scene, seen = scenes[r["scene"]]
        c, s = CATEGORIES.index(r["target"]), last_state(scene, int(r["start"]), acts)
        if seen[s, c]:
            reported += 1
            metres[min(float(np.floor(scene.nearest_instance_distance[s, c] * 2) / 2), 4.0)] += 1
            moves[min(int(scene.distances[s, c]), 6)] += 1
    return n, failed, reported


def main() -> None:
    from akgvp.errors import InputError
    from akgvp.paths import world_paths
    from akgvp.pretrain.detector import LearnedDetector, default_detector_weights

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, help="a runs folder: <row>/<seed-...>/eval/<csv>")
    ap.add_argument("--data-root", default=None, help="data root of the runs' world (default $AKGVP_DATA or ./data)")
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--detector-weights", type=Path, default=None)
    ap.add_argument("--csv", default="episodes.csv", help="episodes.csv (sampled) or episodes-argmax.csv")
    a = ap.parse_args()
    base = world_paths("synthetic", a.profile, a.data_root).base
    try:
        det = LearnedDetector(a.detector_weights or default_detector_weights(base), cache_root=base / "detections")
    except InputError as e:
        raise SystemExit(f"blind_dones.py: {e}") from None
    print(f"detector: {det.stamp}; thresholds: {det.meta.get('threshold_rule', 'not recorded')}")
    scenes: dict[str, tuple] = {}
    metres, moves = Counter(), Counter()
    files = sorted(a.runs.glob(f"*/*/eval/{a.csv}"))
    if not files:
        raise SystemExit(f"blind_dones.py: {a.runs}: no */*/eval/{a.csv}")
    for f in files:
        try:
            n, failed, reported = count(f, base, det, scenes, metres, moves)
        except (InputError, ValueError, IndexError) as e:
            raise SystemExit(f"blind_dones.py: {f}: expected rows of an episodes file of this world's scenes: {e}") from None
        print(f"{f.parent.parent.parent.name:>16} {f.parent.parent.name:>24}  episodes {n}  failed Done {failed / max(n, 1):.3f}"
              f"  of them at a false report {reported / max(failed, 1):.3f}")
    total = max(sum(metres.values()), 1)
    print("false reports by metres to the nearest target (bins of 0.5 m; 4.0 = 4 m or more): "
          + "  ".join(f"{k:.1f}: {v / total:.3f}" for k, v in sorted(metres.items())))
    print("false reports by actions to success (6 = 6 or more): " + "  ".join(f"{k}: {v / total:.3f}" for k, v in sorted(moves.items())))


if __name__ == "__main__":
    main()
