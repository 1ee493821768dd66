"""Gymnasium environments of susp-gym."""

from susp_gym.envs.config import EnvConfig
from susp_gym.envs.quarter_car import QuarterCarActiveEnv

__all__ = ["EnvConfig", "QuarterCarActiveEnv"]
