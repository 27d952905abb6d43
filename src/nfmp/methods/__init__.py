"""Baselines of the NFMP paper behind one :class:`Method` interface.

``tp-cnmp`` and ``c-cnmp`` (:mod:`nfmp.methods.cnmp`), ``nearest`` and ``tp-interp``
(:mod:`nfmp.methods.reference`), and NFMP itself as ``nfmp`` (:mod:`nfmp.methods.nfmp_method`).
:func:`load_method` loads any of them from a run folder.
"""

from nfmp.methods.base import METHODS, Method, load_method, normalise_task_parameters
from nfmp.methods.cnmp import (
    CCNMP,
    CCNMP_PRESETS,
    CNMP,
    CNMP_PRESETS,
    TPCNMP,
    CCNMPPaperEncoder,
    CNMPConfig,
    ImageEncoder,
    TPCNMPEncoderOnly,
)
from nfmp.methods.nfmp_method import NFMPMethod
from nfmp.methods.reference import InterpolationConfig, NearestConfig, NearestDemo, TaskParameterInterpolation

__all__ = [
    "CCNMP",
    "CNMP",
    "CCNMP_PRESETS",
    "CCNMPPaperEncoder",
    "CNMP_PRESETS",
    "METHODS",
    "NFMPMethod",
    "TPCNMP",
    "TPCNMPEncoderOnly",
    "CNMPConfig",
    "ImageEncoder",
    "InterpolationConfig",
    "Method",
    "NearestConfig",
    "NearestDemo",
    "TaskParameterInterpolation",
    "load_method",
    "normalise_task_parameters",
]
