"""The options of the diffusion-policy baselines (:class:`DiffusionPolicyConfig`) and their presets."""

from __future__ import annotations

from dataclasses import dataclass

from nfmp.config import AUTO, MOTION_SPACES
from nfmp.errors import ConfigError

UNET_LEVELS = 3
"""Resolution levels of the temporal U-Net (Diffusion Policy's ``down_dims`` has three); the trajectory is halved
between levels, so ``trajectory_steps`` must be a multiple of ``2 ** (UNET_LEVELS - 1)``."""
INFERENCE_OPTIONS = ("sampling_steps", "samples", "mode_distance", "sampling_seed")
"""The options a fitted run may change at prediction (:meth:`nfmp.methods.Method.configure_inference`)."""


@dataclass(frozen=True)
class DiffusionPolicyConfig:
    """Network, diffusion and training budget of a diffusion policy over whole trajectories.

    Scene encoder. ``diffusion-policy``: the scene image is resized to ``image_size`` pixels, cropped to
    ``crop_size`` (a random crop in training, the centre at prediction, as Diffusion Policy does), mapped to
    [-1, 1] and encoded by a ResNet-18 of base width ``resnet_width`` (64 is the original) with group norm, whose
    last feature map goes through a 1x1 convolution to ``keypoints`` maps, a spatial soft-argmax and a linear layer
    to ``scene_features``. ``diffusion-policy-3d``: ``points`` points of the surface, chosen by farthest-point
    sampling among the samples nearest it, encoded by DP3's point MLP (3-64-128-256, layer norm), max-pooled and
    projected to ``scene_features``.

    Denoiser: a 1-D temporal convolutional U-Net (:data:`UNET_LEVELS` levels of ``unet_width``, twice and four
    times it channels, kernel ``kernel_size``, group norm of ``norm_groups``) whose residual blocks are modulated
    by FiLM from the diffusion step's sinusoidal embedding (``step_embedding``) and the observation: the scene
    features and the start configuration. It predicts the noise of the whole ``trajectory_steps``-step trajectory
    (every column min-max normalised to [-1, 1]; a column constant in the training data is predicted as that
    constant).

    Diffusion: DDPM with ``train_timesteps`` steps and the squared-cosine noise schedule for training, DDIM with
    ``sampling_steps`` steps for prediction, from noise seeded by ``sampling_seed``, the run's training seed and
    the scene's content (a scene's samples do not depend on the scenes predicted with it; two training seeds draw
    different noise). ``samples`` trajectories are drawn per scene; with more than one they are grouped into modes
    (each sample joins the first mode whose mean is within ``mode_distance``, a mean per-step distance in
    normalised units, else starts a new one), returned as the modes' means, the most populated first.

    Training, as Diffusion Policy's authors: AdamW (``lr``, betas 0.95 / 0.999, ``weight_decay``), a linear
    warm-up over ``warmup_steps`` then a cosine decay to zero at ``steps``, batches of ``batch_size`` trajectories
    (demos drawn with replacement, each with its own noise level; each distinct scene of a batch encoded once, with
    one random crop), and an exponential moving average of the weights (decay ``1 - (1 + step) ** -ema_power``
    capped at ``ema_max_decay``) whose weights are the ones kept. The training demos' error (predicted from their
    start) is recorded every ``validate_every`` steps.

    ``motion_space`` as the CNMP baselines' (:data:`nfmp.config.MOTION_SPACES`): ``auto`` learns tool poses for a
    dataset with a robot description and turns them into joints by inverse kinematics.
    """

    preset: str = "paper"
    image_size: int = 96
    crop_size: int = 84
    resnet_width: int = 64
    keypoints: int = 32
    points: int = 512
    scene_features: int = 64
    unet_width: int = 256
    kernel_size: int = 5
    norm_groups: int = 8
    step_embedding: int = 128
    train_timesteps: int = 100
    sampling_steps: int = 10
    samples: int = 1
    mode_distance: float = 0.2
    sampling_seed: int = 0
    steps: int = 50_000
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 500
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    validate_every: int = 500
    trajectory_steps: int = 100
    motion_space: str = AUTO

    def validate(self) -> None:
        multiple = 2 ** (UNET_LEVELS - 1)
        checks = [
            (0 < self.crop_size <= self.image_size, "crop_size must be in 1..image_size"),
            (self.crop_size >= 64, "crop_size must be >= 64: the ResNet-18 divides it by 32, and the spatial soft-argmax needs a map of at least 2x2"),
            (min(self.resnet_width, self.keypoints, self.points, self.scene_features) >= 1, "resnet_width, keypoints, points and scene_features must be >= 1"),
            (self.resnet_width % 16 == 0, "resnet_width must be a multiple of 16 (group norm of channels / 16 groups)"),
            (self.unet_width >= 1 and self.unet_width % self.norm_groups == 0, "unet_width must be a positive multiple of norm_groups"),
            (self.norm_groups >= 1 and self.kernel_size >= 1 and self.kernel_size % 2 == 1, "norm_groups must be >= 1 and kernel_size odd"),
            (self.step_embedding >= 2 and self.step_embedding % 2 == 0, "step_embedding must be even and >= 2"),
            (self.train_timesteps >= 2, "train_timesteps must be >= 2"),
            (1 <= self.sampling_steps <= self.train_timesteps, f"sampling_steps must be in 1..train_timesteps ({self.train_timesteps}), got {self.sampling_steps}"),
            (self.samples >= 1, f"samples must be >= 1, got {self.samples}"),
            (self.mode_distance > 0, "mode_distance must be > 0"),
            (self.steps >= 1 and self.batch_size >= 1 and self.lr > 0, "steps and batch_size must be >= 1 and lr > 0"),
            (self.weight_decay >= 0 and self.warmup_steps >= 0, "weight_decay and warmup_steps must be >= 0"),
            (self.ema_power > 0 and 0 <= self.ema_max_decay < 1, "ema_power must be > 0 and ema_max_decay in [0, 1)"),
            (self.validate_every >= 1, "validate_every must be >= 1"),
            (self.trajectory_steps >= multiple and self.trajectory_steps % multiple == 0, f"trajectory_steps must be a multiple of {multiple} (the U-Net halves it {UNET_LEVELS - 1} times)"),
            (self.motion_space in MOTION_SPACES, f"motion_space must be one of {', '.join(MOTION_SPACES)}, got {self.motion_space!r}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"diffusion-policy config: {message}")


PRESETS = {
    "demo": DiffusionPolicyConfig(preset="demo", resnet_width=32, unet_width=32, batch_size=32, steps=40_000, validate_every=4000),
    "paper": DiffusionPolicyConfig(preset="paper"),
}
"""``paper``: Diffusion Policy's CNN sizes (U-Net 256-512-1024, ResNet-18 of width 64, 96 px images cropped to 84)
and a budget of 50k steps of 64 (not measured here: hours on one CPU core). ``demo``: the sizes two CPU cores afford
(BENCHMARKS.md, "Diffusion Policy baseline"): the ResNet-18 at half its width, the U-Net at an eighth (32-64-128),
batches of 32, and the budget its success curves ask for: 40k steps. Its unseen-scene joint error stops falling
by 8k-16k (peg-in-hole, task D), but success goes on rising past 20k: DP3 on task D 0-8 % at 20k, 42 / 92 % at 40k
(two seeds); the image policy on peg-in-hole gains there only on its training scenes (78 -> 100 %, unseen 0 %).
The tables recorded at 20k (BENCHMARKS.md) name that override."""
