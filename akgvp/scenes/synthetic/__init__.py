"""The embedded synthetic world: procedural iTHOR-like rooms written as contract scenes."""

from .build import GENERATOR_VERSION, generate_scene, is_current

__all__ = ["GENERATOR_VERSION", "generate_scene", "is_current"]
