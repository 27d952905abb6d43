"""Neural-field building blocks: positional encodings, MLPs with shared or per-instance weights, hypernetworks.

Nothing here knows about scenes, motions or robots.
"""

from nfmp.fields.encoding import FourierEncoding, band_weights
from nfmp.fields.hyper import HYPER_FORMS, HyperNetwork
from nfmp.fields.mlp import LayerParams, MLPShape, SharedMLP, batched_mlp

__all__ = ["HYPER_FORMS", "FourierEncoding", "HyperNetwork", "LayerParams", "MLPShape", "SharedMLP", "band_weights", "batched_mlp"]
