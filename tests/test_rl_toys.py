"""Small in-memory setups for the navigator / A3C tests (test-only fakes of the feature store),
and the observation builder checked on them."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from toys import toy_scene

from akgvp.constants import CATEGORY_INDEX, ROOM_TYPES
from akgvp.envs.vec import VecObjectNav
from akgvp.graph.artifact import KnowledgeGraph
from akgvp.graph.observe import view_features
from akgvp.rl.sensors import ObservationBuilder
from akgvp.scenes.world import World


class ArrayStore:
    """Test fake of :class:`akgvp.encoders.store.FeatureStore`: random arrays per global state."""

    def __init__(self, world: World, channels: int = 16, side: int = 7, dim: int = 24, seed: int = 0,
                 informative: bool = False):
        g = np.random.default_rng(seed)
        self.images = g.random((world.n_states, channels, side, side)).astype(np.float16)
        self.object_features = g.standard_normal((22, dim)).astype(np.float32)
        if informative:  # like an aligned encoder: the first 22 channels light up for visible goals
            self.images[:, :22] = world.category_visible[:, :, None, None]
            self.object_features = np.eye(22, dim, dtype=np.float32)
        self.image_shape = (channels, side, side)

    def gather(self, global_states: np.ndarray) -> np.ndarray:
        return self.images[np.asarray(global_states)]


def toy_world(width: int = 4, depth: int = 3) -> World:
    return World([toy_scene("FloorPlan1", width, depth)])


def toy_graphs(dim: int = 24, zones: int = 4, seed: int = 1) -> dict[str, KnowledgeGraph]:
    g = np.random.default_rng(seed)
    out = {}
    for rt in ROOM_TYPES:
        e = g.random((zones, zones)).astype(np.float32)
        e = (e + e.T) / 2
        np.fill_diagonal(e, 1.0)
        out[rt] = KnowledgeGraph(rt, g.standard_normal((zones, dim)).astype(np.float32), e)
    return out


def toy_setup(width: int = 4, depth: int = 3, **store_kw):
    """``(world, builder, graphs)`` on a toy scene with random features."""
    world = toy_world(width, depth)
    store = ArrayStore(world, **store_kw)
    builder = ObservationBuilder(world, store, view_features(world, store.object_features))
    return world, builder, toy_graphs(store.object_features.shape[1])


def test_builder_gathers_the_rows_of_each_state():
    world, builder, _ = toy_setup()
    env = VecObjectNav(world, 5, seed=3)
    eo = env.reset()
    obs = builder(eo)
    assert obs.f_img.shape == (5, 16, 7, 7) and obs.f_img.dtype == torch.float32
    np.testing.assert_allclose(obs.f_img.numpy(), builder.store.images[eo.state].astype(np.float32))
    np.testing.assert_array_equal(obs.f_obj.numpy(), builder.store.object_features[eo.target])
    np.testing.assert_array_equal(obs.visible.numpy(), world.category_visible[eo.state])
    assert obs.episode_start.all() and (obs.prev_action == -1).all()
    assert builder.dims.img_channels == 16 and builder.dims.obj_dim == 24 and builder.dims.img_size == 7


def test_detector_none_reports_nothing_and_oracle_the_ground_truth():
    world, builder, _ = toy_setup()
    fridge_view = int(np.flatnonzero(world.category_visible[:, CATEGORY_INDEX["Fridge"]])[0])
    eo = VecObjectNav(world, 1, seed=0).reset()
    eo.state[:] = fridge_view
    blind = ObservationBuilder(world, builder.store, detector="none")
    assert bool(builder(eo).visible[0, CATEGORY_INDEX["Fridge"]])
    assert not blind(eo).visible.any() and not blind(eo).view_has_object.any()
    assert not blind(eo).view_feature.any() and bool(builder(eo).view_has_object[0])
    with pytest.raises(ValueError, match="detector"):
        ObservationBuilder(world, builder.store, detector="dino")


def test_builder_view_feature_is_the_visible_objects_mean():
    world, builder, _ = toy_setup()
    fridge_view = int(np.flatnonzero(world.category_visible[:, CATEGORY_INDEX["Fridge"]])[0])
    eo = VecObjectNav(world, 1, seed=0).reset()
    eo.state[:] = fridge_view
    obs = builder(eo)
    assert bool(obs.view_has_object[0])
    np.testing.assert_allclose(obs.view_feature[0].numpy(), builder.store.object_features[CATEGORY_INDEX["Fridge"]], rtol=1e-6)


def test_previous_probabilities_are_fed_back_and_zero_where_an_episode_starts():
    from akgvp.policy.base import create_navigator

    world, builder, graphs = toy_setup()
    env = VecObjectNav(world, 3, seed=0)
    eo = env.reset()
    assert not builder(eo).prev_probs.any()  # nothing fed yet: zeros
    probs = torch.softmax(torch.randn(3, 6), 1)
    eo = env.step(np.array([1, 5, 1]))[0]  # row 1 calls Done: its next observation starts an episode
    assert bool(eo.episode_start[1]) and not bool(eo.episode_start[0])
    fed = builder(eo, probs).prev_probs
    assert torch.equal(fed[0], probs[0]) and torch.equal(fed[2], probs[2]) and not fed[1].any()
    # the released rows read them; AKGVP-Base (paper III-C) reads the one-hot previous action
    obs = builder(eo, probs)
    other = builder(eo, torch.softmax(torch.randn(3, 6), 1))
    for name, reads in (("baseline", True), ("lstde", True), ("akgvp-released", True), ("akgvp-base", False)):
        nav = create_navigator(name, builder.dims, {}, train_world=world, graphs=graphs)
        assert nav.act.source == ("probs" if reads else "one-hot")
        assert torch.equal(nav.act(obs), nav.act(other)) != reads
