"""Classical active-suspension controllers as stable-baselines3-style policies."""

from baselines.base import Controller
from baselines.passive import Passive

CONTROLLERS: dict[str, type[Controller]] = {"passive": Passive}

__all__ = ["CONTROLLERS", "Controller", "Passive"]
