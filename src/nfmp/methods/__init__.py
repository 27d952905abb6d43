"""Baselines of the NFMP paper behind one :class:`Method` interface.

``tp-cnmp`` and ``c-cnmp`` and their NFMP-paper variants (:mod:`nfmp.methods.cnmp`), ``nearest`` and
``tp-interp`` (:mod:`nfmp.methods.reference`), ``diffusion-policy`` and ``diffusion-policy-3d``
(:mod:`nfmp.methods.diffusion`), and NFMP itself as ``nfmp`` (:mod:`nfmp.methods.nfmp_method`).
Every method's ``predict`` answers with a :class:`MethodPrediction`; :func:`load_method` loads any of them from a
run folder.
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
from nfmp.methods.diffusion import DIFFUSION_PRESETS, DiffusionPolicy, DiffusionPolicy3D, DiffusionPolicyConfig
from nfmp.methods.nfmp_method import NFMPMethod
from nfmp.methods.prediction import MethodPrediction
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
    "DIFFUSION_PRESETS",
    "DiffusionPolicy",
    "DiffusionPolicy3D",
    "DiffusionPolicyConfig",
    "ImageEncoder",
    "InterpolationConfig",
    "Method",
    "MethodPrediction",
    "NearestConfig",
    "NearestDemo",
    "TaskParameterInterpolation",
    "load_method",
    "normalise_task_parameters",
]
