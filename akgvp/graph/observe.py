"""What a position or a view "sees" as a feature: eq. 1 of the paper and its one-view form.

The paper detects goal objects with Faster R-CNN; this project reads them from the scene
contract (ground truth, ``Scene.category_visible``). Every function takes a ``detector``: a
callable ``Scene -> (N, 22) bool`` (goal category k detected in state s). That is the seam where
a real detector's output could replace ground truth (e.g. a table of Faster R-CNN detections per
state), with no other change.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from ..constants import CATEGORIES, CATEGORY_INDEX, VIEWS_PER_POSITION
from ..errors import InputError
from ..scenes.contract import Scene
from ..scenes.world import World

#: ``Scene -> (N, 22) bool``: goal category k detected in state s (alpha_k of eq. 1 per view).
Detector = Callable[[Scene], np.ndarray]


def ground_truth_detector(scene: Scene) -> np.ndarray:
    """``(N, 22)`` bool from the scene contract (objects visible within 1.5 m)."""
    return np.asarray(scene.category_visible, dtype=bool)


def masked_detector(held_out: Iterable[str], base: Detector = ground_truth_detector) -> Detector:
    """A detector that never reports the ``held_out`` categories (zero-shot graphs, Table II)."""
    cols = [CATEGORY_INDEX[c] for c in held_out]

    def detect(scene: Scene) -> np.ndarray:
        out = np.array(base(scene), dtype=bool, copy=True)
        out[:, cols] = False
        return out

    return detect


def _check_objects(object_features: np.ndarray) -> np.ndarray:
    f = np.asarray(object_features, dtype=np.float32)
    if f.ndim != 2 or f.shape[0] != len(CATEGORIES) or not np.isfinite(f).all():
        raise InputError(None, "object_features", f"a finite ({len(CATEGORIES)}, D) array", f.shape)
    return f


def _detections(scene: Scene, detector: Detector | None) -> np.ndarray:
    det = np.asarray((detector or ground_truth_detector)(scene), dtype=bool)
    if det.shape != (scene.n_states, len(CATEGORIES)):
        raise InputError(scene.path, "detector", f"({scene.n_states}, {len(CATEGORIES)}) bool", det.shape)
    return det


def mean_of_detected(alpha: np.ndarray, object_features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``sum_k alpha_k f_obj,k / sum_k alpha_k`` per row: ``(n, 22) counts, (22, D) -> (n, D), (n,)``.

    Rows with no detection get the zero vector and ``False``.
    """
    alpha = np.asarray(alpha, dtype=np.float32)
    count = alpha.sum(1)
    feats = alpha @ _check_objects(object_features)
    has = count > 0
    feats[has] /= count[has, None]
    return feats.astype(np.float32), has


def position_features(scene: Scene, object_features: np.ndarray, detector: Detector | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1: f_(x,z) of every position, ``(P, D)`` float32, and ``has_object (P,)`` bool.

    ``f_(x,z) = sum_{theta1, theta2, k} alpha_k f_obj,k / (|theta1||theta2| sum_k alpha_k)`` with
    alpha_k per view and ``sum_k alpha_k`` read as the mean count per view, so the denominator is
    the number of (view, visible goal category) pairs over the 16 views: f_(x,z) is the mean of
    f_obj over those pairs (a category seen from 3 views weighs 3 times one seen from 1).
    Positions where no view sees a goal object get 0 and ``has_object=False`` (left out of
    K-means, see :mod:`akgvp.graph.zones`).
    """
    det = _detections(scene, detector)
    per_position = det.reshape(scene.n_positions, VIEWS_PER_POSITION, len(CATEGORIES)).sum(1)
    return mean_of_detected(per_position, object_features)


def view_weights(world: World, detector: Detector | None = None) -> np.ndarray:
    """``(G, 22)`` float32 weights w with ``f_(x_t,z_t) = w @ f_obj``: 1/count on the goal
    categories detected in each global state's view, 0 elsewhere (all-zero row: nothing seen).

    The compact form of :func:`view_features` (22 numbers per state instead of D).
    """
    det = np.concatenate([_detections(s, detector) for s in world.scenes]).astype(np.float32)
    count = det.sum(1, keepdims=True)
    return np.divide(det, count, out=np.zeros_like(det), where=count > 0)


def view_features(world: World, object_features: np.ndarray, detector: Detector | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """f_(x_t,z_t) of every global state's current view only (eq. 1 without the view average,
    as eq. 4 uses it): ``(G, D)`` float32 mean of f_obj over the goal categories visible in the
    view, and ``has_object (G,)`` bool (False and a zero row when the view sees none)."""
    w = view_weights(world, detector)
    return (w @ _check_objects(object_features)).astype(np.float32, copy=False), w.sum(1) > 0
