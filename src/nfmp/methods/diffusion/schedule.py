"""The diffusion of the baselines, from the ``diffusers`` library (the ``diffusion`` extra): DDPM noise for
training, DDIM sampling (:func:`sample`), and the grouping of several samples of a scene into modes
(:func:`group_modes`)."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import torch

from nfmp.errors import ConfigError
from nfmp.methods.diffusion.config import DiffusionPolicyConfig
from nfmp.methods.diffusion.network import DiffusionPolicyNetwork

INSTALL_HINT = "pip install 'nfmp[diffusion]'"
NOISE_SCHEDULE = "squaredcos_cap_v2"
"""Diffusion Policy's noise schedule (the cosine schedule of Nichol & Dhariwal 2021)."""


def diffusers() -> ModuleType:
    """The ``diffusers`` module, or a :class:`ConfigError` saying how to install it."""
    try:
        import diffusers as module
    except ImportError as err:
        raise ConfigError(f"the diffusion baselines need diffusers ({err}); install it with: {INSTALL_HINT}") from None
    return module


def training_scheduler(config: DiffusionPolicyConfig):
    """The DDPM scheduler whose ``add_noise`` makes the training inputs (Diffusion Policy's settings)."""
    return diffusers().DDPMScheduler(
        num_train_timesteps=config.train_timesteps, beta_schedule=NOISE_SCHEDULE, clip_sample=True, prediction_type="epsilon"
    )


@torch.no_grad()
def sample(network: DiffusionPolicyNetwork, cond: torch.Tensor, steps: int, dims: int, config: DiffusionPolicyConfig, generator: torch.Generator) -> torch.Tensor:
    """Normalised trajectories ``(B, steps, dims)`` for the conditioning ``cond (B, c)``: DDIM with
    ``config.sampling_steps`` steps from Gaussian noise drawn with ``generator`` (on the CPU, so a seed gives the
    same samples on every device)."""
    scheduler = diffusers().DDIMScheduler(
        num_train_timesteps=config.train_timesteps, beta_schedule=NOISE_SCHEDULE, clip_sample=True, prediction_type="epsilon", set_alpha_to_one=True
    )
    scheduler.set_timesteps(config.sampling_steps)
    x = torch.randn(len(cond), steps, dims, generator=generator).to(cond.device)
    for t in scheduler.timesteps:
        noise = network(x, t.expand(len(cond)).to(cond.device), cond)
        x = scheduler.step(noise, t, x).prev_sample
    return x


def group_modes(samples: np.ndarray, distance: float) -> tuple[list[np.ndarray], np.ndarray]:
    """Group K samples ``(K, T, d)`` (normalised units) of one scene into modes.

    Each sample, in order, joins the first mode whose mean is within ``distance`` of it (mean over steps of the
    L2 distance), else starts one. Returns the modes' member indices, the most populated first (ties: the first
    formed), and their shares of the samples ``(M,)``.
    """
    members: list[list[int]] = []
    means: list[np.ndarray] = []
    for index, trajectory in enumerate(samples):
        gaps = [np.linalg.norm(trajectory - mean, axis=-1).mean() for mean in means]
        if gaps and min(gaps) <= distance:
            mode = int(np.argmin(gaps))
            members[mode].append(index)
            means[mode] = samples[members[mode]].mean(axis=0)
        else:
            members.append([index])
            means.append(trajectory.copy())
    order = sorted(range(len(members)), key=lambda m: -len(members[m]))
    return [np.array(members[m]) for m in order], np.array([len(members[m]) / len(samples) for m in order])
