"""Motion modalities: each motion representation is a plug-in registered here by name.

``explicit`` (:class:`ExplicitMotion`, time -> joint values) and ``implicit`` (:class:`ImplicitMotion`, a cost over
(state, time) whose minimising paths are the motions, several per scene where several are right) are built in; :func:`register_motion_modality` adds
another (see docs/method.md, "Adding a modality").
"""

from nfmp.config import MotionOptions
from nfmp.motions.base import MotionModality, MotionSolutions, best_trajectories
from nfmp.motions.explicit import ExplicitMotion, ExplicitTargets
from nfmp.motions.implicit import ImplicitMotion, ImplicitOptions, ImplicitTargets
from nfmp.registry import Registry

MOTION_MODALITIES = Registry("motion modality")
"""Every registered motion modality by name."""


def register_motion_modality(cls: type[MotionModality]) -> type[MotionModality]:
    """Class decorator (or call) that makes a motion modality known by its ``name``, and its ``options`` as the
    ``model.motion`` section of that name."""
    MotionOptions.register(cls.name, cls.options)
    return MOTION_MODALITIES.register(cls)


def unregister_motion_modality(name: str) -> None:
    """Forget the motion modality ``name`` everywhere :func:`register_motion_modality` made it known."""
    for registry in (MOTION_MODALITIES, MotionOptions.choices):
        registry.pop(name, None)


def motion_modality(name: str) -> type[MotionModality]:
    """The motion modality class called ``name``; :class:`ConfigError` listing the known ones otherwise."""
    return MOTION_MODALITIES.lookup(name)


register_motion_modality(ExplicitMotion)
register_motion_modality(ImplicitMotion)

__all__ = [
    "MOTION_MODALITIES",
    "ExplicitMotion",
    "ExplicitTargets",
    "ImplicitMotion",
    "ImplicitOptions",
    "ImplicitTargets",
    "MotionModality",
    "MotionSolutions",
    "motion_modality",
    "best_trajectories",
    "register_motion_modality",
    "unregister_motion_modality",
]
