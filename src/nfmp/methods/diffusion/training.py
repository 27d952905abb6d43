"""How a diffusion baseline is trained: the DDPM noise objective on whole trajectories, AdamW with warm-up and
cosine decay, and an exponential moving average of the weights (:func:`train`), with Diffusion Policy's
settings; the noise scheduler and the learning-rate schedule are ``diffusers``', the average torch's
:class:`~torch.optim.swa_utils.AveragedModel` (``diffusers``' own EMA class imports its whole model zoo, seconds
per process)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch.optim.swa_utils import AveragedModel
from tqdm.auto import tqdm

from nfmp.methods.diffusion.config import DiffusionPolicyConfig
from nfmp.methods.diffusion.network import DiffusionPolicyNetwork
from nfmp.methods.diffusion.schedule import diffusers, training_scheduler


@dataclass
class TrainingData:
    """What the denoiser learns from, on the training device.

    Attributes:
        trajectories: ``(N, T, d)`` normalised trajectories (the learned columns, in [-1, 1]).
        starts: ``(N, d)`` their normalised start configurations.
        scenes: ``(N, ...)`` the encoder's inputs, one per demo.
        augment: ``(scenes (B, ...), generator) -> (B, ...)`` the training augmentation of a batch of scene inputs
            (a random crop for images).
    """

    trajectories: torch.Tensor
    starts: torch.Tensor
    scenes: torch.Tensor
    augment: Callable[[torch.Tensor, torch.Generator], torch.Tensor]


def train(
    build: Callable[[], DiffusionPolicyNetwork],
    data: TrainingData,
    config: DiffusionPolicyConfig,
    seed: int,
    name: str,
    show_progress: bool,
    on_check: Callable[[int, DiffusionPolicyNetwork], None],
) -> DiffusionPolicyNetwork:
    """Train a fresh network ``build()`` (moved to the data's device; its initial weights drawn from ``seed`` too)
    for ``config.steps`` steps from ``seed``; returns the exponential moving average of its weights, a network of
    its own (in eval mode).

    ``on_check(step, average)`` runs every ``config.validate_every`` steps and after the last with the average as
    it is then (eval mode; it must not train it).
    """
    library = diffusers()
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    device = data.trajectories.device
    network = build().to(device)
    scheduler = training_scheduler(config)
    parameters = list(network.parameters())
    optimizer = torch.optim.AdamW(parameters, lr=config.lr, betas=(0.95, 0.999), eps=1e-8, weight_decay=config.weight_decay, foreach=True)
    lr_schedule = library.optimization.get_cosine_schedule_with_warmup(optimizer, config.warmup_steps, config.steps)

    def blend(averages: list[torch.Tensor], currents: list[torch.Tensor], updates: torch.Tensor) -> None:
        """Diffusion Policy's EMA step, in place on every tensor at once: the decay grows as
        ``1 - (1 + updates) ** -power`` up to its cap."""
        decay = min(config.ema_max_decay, 1.0 - (1.0 + float(updates)) ** -config.ema_power)
        torch._foreach_lerp_(averages, currents, 1.0 - decay)

    ema = AveragedModel(network, multi_avg_fn=blend, use_buffers=False)
    ema.eval()
    network.train()
    with tqdm(total=config.steps, desc=name, disable=not show_progress, unit="step") as bar:
        for step in range(1, config.steps + 1):
            demos = torch.randint(len(data.trajectories), (config.batch_size,), generator=generator)
            # every distinct scene of the batch is encoded once (the image encoder dominates a step's cost)
            distinct, inverse = demos.unique(return_inverse=True)
            scenes = data.augment(data.scenes[distinct.to(device)], generator).to(device)
            cond = network.condition(scenes, data.starts[distinct.to(device)])[inverse.to(device)]
            clean = data.trajectories[demos.to(device)]
            noise = torch.randn(clean.shape, generator=generator).to(device)
            timesteps = torch.randint(config.train_timesteps, (config.batch_size,), generator=generator).to(device)
            loss = torch.nn.functional.mse_loss(network(scheduler.add_noise(clean, noise, timesteps), timesteps, cond), noise)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            lr_schedule.step()
            ema.update_parameters(network)
            bar.update(1)
            bar.set_postfix(loss=f"{loss.item():.3g}")
            if step % config.validate_every == 0 or step == config.steps:
                on_check(step, ema.module)
    return ema.module.eval()
