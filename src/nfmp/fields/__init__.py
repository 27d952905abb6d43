"""Neural-field building blocks: positional encodings, the coarse-to-fine schedule, MLPs with shared or
per-instance weights, hypernetworks and the template + deformation field.

Nothing here knows about scenes, motions or robots.
"""

from nfmp.fields.config import HYPER_FORMS, FieldConfig, HyperConfig
from nfmp.fields.deformed import DeformedTemplateField
from nfmp.fields.encoding import FourierEncoding
from nfmp.fields.hyper import HyperNetwork
from nfmp.fields.mlp import LayerParams, MLPShape, SharedMLP, batched_mlp
from nfmp.fields.schedule import ALL_BANDS, BandMask, CoarseToFine

__all__ = [
    "ALL_BANDS",
    "HYPER_FORMS",
    "BandMask",
    "CoarseToFine",
    "DeformedTemplateField",
    "FieldConfig",
    "HyperConfig",
    "FourierEncoding",
    "HyperNetwork",
    "LayerParams",
    "MLPShape",
    "SharedMLP",
    "batched_mlp",
]
