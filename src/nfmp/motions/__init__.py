"""Motion modalities: each motion representation is a plug-in registered here by name.

``explicit`` (:class:`ExplicitMotion`, time -> joint values) and ``implicit`` (:class:`ImplicitMotion`, a cost over
(state, time) whose minimising paths are the motions, several per scene where several are right) are built in; :func:`register_motion_modality` adds
another (see docs/method.md, "Adding a modality").
"""

from nfmp.errors import ConfigError
from nfmp.motions.base import MotionModality, MotionSolutions, best_trajectories
from nfmp.motions.explicit import ExplicitMotion, ExplicitTargets
from nfmp.motions.implicit import ImplicitMotion, ImplicitTargets

MOTION_MODALITIES: dict[str, type[MotionModality]] = {}
"""Every registered motion modality by name."""


def register_motion_modality(cls: type[MotionModality]) -> type[MotionModality]:
    """Class decorator (or call) that makes a motion modality known by its ``name``."""
    MOTION_MODALITIES[cls.name] = cls
    return cls


def motion_modality(name: str) -> type[MotionModality]:
    """The motion modality class called ``name``; :class:`ConfigError` listing the known ones otherwise."""
    if name not in MOTION_MODALITIES:
        raise ConfigError(f"unknown motion modality {name!r}; known: {', '.join(MOTION_MODALITIES)}")
    return MOTION_MODALITIES[name]


register_motion_modality(ExplicitMotion)
register_motion_modality(ImplicitMotion)

__all__ = [
    "MOTION_MODALITIES",
    "ExplicitMotion",
    "ExplicitTargets",
    "ImplicitMotion",
    "ImplicitTargets",
    "MotionModality",
    "MotionSolutions",
    "motion_modality",
    "best_trajectories",
    "register_motion_modality",
]
