"""Classical active-suspension controllers as stable-baselines3-style policies.

``CONTROLLERS`` maps each shipped name to its class; every class builds from an
env with ``Controller.from_env(env)`` (nominal model, control period, force limit).
"""

from baselines.base import Controller, ForceLowPass
from baselines.dlqr import DLQR
from baselines.lqr import LQR, SDRELQR
from baselines.mpc import MPC, MPCPreview, MPCPreviewSmooth
from baselines.passive import Passive
from baselines.pismc import PISMC, PaperPISMC
from baselines.skyhook import Skyhook

CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls
    for cls in (Passive, Skyhook, LQR, SDRELQR, PaperPISMC, PISMC, DLQR, MPC, MPCPreview, MPCPreviewSmooth)
}

__all__ = [
    "CONTROLLERS",
    "DLQR",
    "LQR",
    "MPC",
    "PISMC",
    "SDRELQR",
    "Controller",
    "ForceLowPass",
    "MPCPreview",
    "MPCPreviewSmooth",
    "PaperPISMC",
    "Passive",
    "Skyhook",
]
