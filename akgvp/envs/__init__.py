"""ObjectNav environments over the scene contract, metrics and fixed episodes."""

from .config import RewardConfig
from .episodes import Episode, load_episodes
from .vec import EnvObs, VecObjectNav

__all__ = ["EnvObs", "Episode", "RewardConfig", "VecObjectNav", "load_episodes"]
