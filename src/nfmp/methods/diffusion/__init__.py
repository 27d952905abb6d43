"""Diffusion policies over whole trajectories as baselines: Diffusion Policy (Chi et al., RSS 2023) on scene
images and its point-cloud successor DP3 (Ze et al., RSS 2024) on surface scenes.

Each predicts the **whole** trajectory of a scene at once (the benchmark's 100 steps) from one observation, the
scene and the start configuration, as the open-loop use of diffusion in Motion Planning Diffusion (Carvalho et al.,
IROS 2023) does: a 1-D temporal convolutional U-Net conditioned through FiLM, trained with the DDPM noise
objective, sampled with DDIM, with an exponential moving average of the weights and its authors' AdamW with
warm-up and cosine decay. Several samples per scene are grouped into modes (a scene with several right motions).
The diffusion schedules, the EMA and the learning-rate schedule come from ``diffusers`` (the ``diffusion`` extra,
imported only when a method trains or predicts); the networks are this package's.

The modules: :mod:`~nfmp.methods.diffusion.config` (options and presets), :mod:`~nfmp.methods.diffusion.encoders`
(the image and point encoders), :mod:`~nfmp.methods.diffusion.network` (the U-Net), :mod:`~nfmp.methods.diffusion.schedule`
(noise, sampling, modes), :mod:`~nfmp.methods.diffusion.training` (the training loop) and
:mod:`~nfmp.methods.diffusion.method` (the registered methods).
"""

from nfmp.methods.diffusion.config import PRESETS as DIFFUSION_PRESETS
from nfmp.methods.diffusion.config import DiffusionPolicyConfig
from nfmp.methods.diffusion.method import DiffusionMethod, DiffusionPolicy, DiffusionPolicy3D

__all__ = ["DIFFUSION_PRESETS", "DiffusionMethod", "DiffusionPolicy", "DiffusionPolicy3D", "DiffusionPolicyConfig"]
