"""Push-T (gym-pusht conventions) in MJX."""

from envs.pusht.env import OBS_TYPES, PushT, default_config
from envs.pusht.geometry import GOAL_POSE, coverage, keypoints

__all__ = ["GOAL_POSE", "OBS_TYPES", "PushT", "coverage", "default_config", "keypoints"]
