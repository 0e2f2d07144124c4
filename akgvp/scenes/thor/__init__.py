"""AI2-THOR back end: collect scenes of the contract from the Unity simulator."""

from .collect import collect, collect_scene, make_controller
from .settings import ThorSettings, load_settings

__all__ = ["ThorSettings", "collect", "collect_scene", "load_settings", "make_controller"]
