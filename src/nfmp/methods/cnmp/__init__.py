"""Conditional Neural Movement Primitives (Seker et al., RSS 2019) as the NFMP paper's baselines.

One batched, masked core (:class:`CNMP`) with a conditioning encoder in front of it:

- **TP-CNMP** (:class:`TPCNMP`): the conditioning is the demo's task parameters, mapped to [-1, 1] with the
  training dataset's ``task_parameter_bounds`` (kept in the checkpoint, so test grids map the same way).
- **C-CNMP** (:class:`CCNMP`): the conditioning is a CNN embedding of the scene image (RGB in [0, 1],
  normalised with the training images), trained end to end with the rest.
- The NFMP paper's definitions, as named variants that pin the options defining them: ``tp-cnmp-encoder``
  (:class:`TPCNMPEncoderOnly`, task parameters in the encoder only) and ``c-cnmp-dcgan``
  (:class:`CCNMPPaperEncoder`, the paper's DCGAN-style CNN, its code in the encoder only).

The encoder sees observation tuples ``[conditioning, t, q]``, its outputs are mean-pooled over the observed
points (a mask lets demos with different observation counts share one batch), and the decoder maps
``[r, c, t]`` (``[r, t]`` for the encoder-only variants) to a Gaussian (mean, std) per joint. Trajectories are
standardised per joint with the training split's mean and std. Training minimises the Gaussian negative
log-likelihood of random target points given random observation points of the same demo.

Prediction for a new scene conditions on the conditioning and the **start configuration** ``(t = 0, q_0)``
only, as the paper's baselines do: the trajectory of a new scene is unknown. ``q_0`` is the mean start of the
training trajectories (in the simulated tasks and the synthetic task every demo starts at the same home
pose). The mean is decoded at every requested time step.

The modules: :mod:`~nfmp.methods.cnmp.config` (options and presets), :mod:`~nfmp.methods.cnmp.encoders` (the scene
CNNs), :mod:`~nfmp.methods.cnmp.network` (the CNMP network), :mod:`~nfmp.methods.cnmp.training` (sampling, loss,
training loop and model selection) and :mod:`~nfmp.methods.cnmp.method` (the registered methods).
"""

from nfmp.methods.cnmp.config import CCNMP_PRESETS, CNMP_PRESETS, CNMPConfig
from nfmp.methods.cnmp.encoders import ImageEncoder
from nfmp.methods.cnmp.method import CCNMP, TPCNMP, CCNMPPaperEncoder, TPCNMPEncoderOnly
from nfmp.methods.cnmp.network import CNMP

__all__ = [
    "CCNMP",
    "CCNMP_PRESETS",
    "CCNMPPaperEncoder",
    "CNMP",
    "CNMP_PRESETS",
    "CNMPConfig",
    "ImageEncoder",
    "TPCNMP",
    "TPCNMPEncoderOnly",
]
