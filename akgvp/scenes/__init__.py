"""Scenes: the scene contract (one folder per scene) and the back ends that produce it."""

from .contract import Scene, SceneObject, load_scene, write_scene
from .world import World

__all__ = ["Scene", "SceneObject", "World", "load_scene", "write_scene"]
