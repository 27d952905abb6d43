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
``[r, c, t]`` (``[r, t]`` for the encoder-only variants) to a Gaussian (mean, std) per joint. Trajectories are standardised per joint with the training
split's mean and std. Training minimises the Gaussian negative log-likelihood of random target points given
random observation points of the same demo.

Prediction for a new scene conditions on the conditioning and the **start configuration** ``(t = 0, q_0)``
only, as the paper's baselines do: the trajectory of a new scene is unknown. ``q_0`` is the mean start of the
training trajectories (in the simulated tasks and the synthetic task every demo starts at the same home
pose). The mean is decoded at every requested time step.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from abc import abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, ClassVar

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from nfmp.checkpoint import load_module_state
from nfmp.data import DemonstrationSet
from nfmp.device import resolve_device
from nfmp.errors import ConfigError, DatasetError
from nfmp.eval.metrics import joint_error
from nfmp.fields.mlp import MLPShape, SharedMLP
from nfmp.methods.base import (
    Method,
    normalise_task_parameters,
    register,
    require_task_parameters,
    require_tensor,
)

SELECTIONS = ("final", "validation")
LR_DECAYS = ("cosine", "none")
IMAGE_NORMALISATIONS = ("mean-image", "none")
_MIN_TRAJECTORY_SCALE = 1e-3
_PREDICT_BATCH = 64


@dataclass(frozen=True)
class CNMPConfig:
    """Sizes and training budget of a CNMP baseline.

    Network: encoder ``encoder_layers`` linear layers of ``width`` (ReLU between, last linear); decoder
    ``[r, t] -> decoder_hidden_layers x width -> 2n`` (``[r, c, t]`` with ``condition_decoder``: the conditioning
    ``c`` in every target query as well, as the original CNMP's task-parameter experiment feeds it); std =
    softplus + ``min_std`` (standardised units). C-CNMP's image input is normalised by ``image_normalisation``
    (:func:`image_normalisation`) and encoded by the ``image_encoder`` backbone (:data:`IMAGE_BACKBONES`); TP-CNMP
    ignores both.

    Training: Adam at ``lr`` (the gradient norm clipped to ``grad_clip`` when it is above 0); each step draws
    ``demos_per_step`` training demos (with replacement), and for each 1..``max_observations`` observation
    points and ``targets_per_demo`` target points at distinct time indices of its ``trajectory_steps``-step
    trajectory; with ``observe_start`` the first observation is always the start configuration (t = 0), which is
    what prediction conditions on (the original CNMP and the NFMP paper's baselines sample every observation at
    random).

    Budget, by ``selection``:

    - ``final`` (the original CNMP's fixed budget): train on every demo for ``steps`` steps and keep the final
      weights; with ``lr_decay="cosine"`` the learning rate falls from ``lr`` to ``lr * final_lr_fraction`` along
      a half cosine, so the last weights sit at a converged point instead of wherever the last step of a
      constant-rate run happened to land.
    - ``validation``: one demo of every ``validation_every_nth`` (at least one, when there are two or more demos)
      is held out, and every ``validate_every`` steps the held-out demos are predicted from their start
      configuration. Training stops at ``steps`` or once ``patience`` validations in a row have not improved on
      the best (0: never early). With ``refit`` the method is then trained again from the same seed on **all**
      demos for the best number of steps and those final weights are kept; without it, the best weights of the
      split run are kept (and the held-out demos are never trained on). Constant learning rate only.

    Either way the error of the training demos (predicted from their start) is recorded every ``validate_every``
    steps in the training info's ``history``.
    """

    preset: str = "paper"
    width: int = 128
    encoder_layers: int = 5
    decoder_hidden_layers: int = 4
    min_std: float = 1e-2
    steps: int = 100_000
    lr: float = 1e-4
    demos_per_step: int = 16
    max_observations: int = 5
    targets_per_demo: int = 10
    observe_start: bool = True
    condition_decoder: bool = True
    selection: str = "final"
    lr_decay: str = "cosine"
    final_lr_fraction: float = 0.01
    validate_every: int = 1000
    validation_every_nth: int = 5
    patience: int = 20
    refit: bool = True
    grad_clip: float = 0.0
    image_normalisation: str = "mean-image"
    image_encoder: str = "dcgan"
    trajectory_steps: int = 100

    def validate(self) -> None:
        checks = [
            (self.width >= 1 and self.encoder_layers >= 1 and self.decoder_hidden_layers >= 1, "layer sizes must be >= 1"),
            (self.min_std >= 0, "min_std must be >= 0"),
            (self.steps >= 1 and self.lr > 0, "steps must be >= 1 and lr > 0"),
            (self.demos_per_step >= 1, "demos_per_step must be >= 1"),
            (self.max_observations >= 1 and self.targets_per_demo >= 1, "max_observations and targets_per_demo must be >= 1"),
            (self.max_observations + self.targets_per_demo <= self.trajectory_steps, "max_observations + targets_per_demo must not exceed trajectory_steps"),
            (self.validate_every >= 1, "validate_every must be >= 1"),
            (self.validation_every_nth >= 2, "validation_every_nth must be >= 2"),
            (self.patience >= 0, "patience must be >= 0"),
            (self.grad_clip >= 0, "grad_clip must be >= 0"),
            (self.selection in SELECTIONS, f"selection must be one of {', '.join(SELECTIONS)}, got {self.selection!r}"),
            (self.lr_decay in LR_DECAYS, f"lr_decay must be one of {', '.join(LR_DECAYS)}, got {self.lr_decay!r}"),
            (0 < self.final_lr_fraction <= 1, "final_lr_fraction must be in (0, 1]"),
            (
                self.image_encoder in IMAGE_BACKBONES,
                f"image_encoder must be one of {', '.join(IMAGE_BACKBONES)}, got {self.image_encoder!r}",
            ),
            (
                self.image_normalisation in IMAGE_NORMALISATIONS,
                f"image_normalisation must be one of {', '.join(IMAGE_NORMALISATIONS)}, got {self.image_normalisation!r}",
            ),
            (
                self.selection == "final" or self.lr_decay == "none",
                "selection 'validation' chooses a step count on a constant learning rate; set lr_decay='none'",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"CNMP config: {message}")


CNMP_PRESETS = {
    "demo": CNMPConfig(preset="demo", steps=20_000, lr=1e-3, demos_per_step=8, grad_clip=1.0),
    "paper": CNMPConfig(preset="paper", steps=200_000, demos_per_step=16),
}
"""``demo``: 20k batched steps at lr 1e-3 decaying to 1e-5, the gradient norm clipped to 1, final weights (a few
minutes on one CPU core; chosen from the learning curves in docs/baselines.md). ``paper``: the original CNMP's
learning rate 1e-4 for 200k steps of 16 demos (the original used 1-2M steps of batch size 1); not measured here.
Both have the original task-parameter experiment's depth (encoder 5 layers, decoder 4 hidden) and feed the
conditioning to the decoder too."""


def pinned_presets(presets: dict[str, CNMPConfig], pinned: dict[str, object]) -> dict[str, CNMPConfig]:
    """``presets`` with the ``pinned`` options of a named variant set."""
    return {name: dataclasses.replace(config, **pinned) for name, config in presets.items()}


CCNMP_PRESETS = {
    "demo": dataclasses.replace(CNMP_PRESETS["demo"], steps=10_000, image_encoder="spatial-softmax"),
    "paper": dataclasses.replace(CNMP_PRESETS["paper"], image_encoder="spatial-softmax"),
}
"""C-CNMP's presets: as :data:`CNMP_PRESETS` with the spatial-softmax scene encoder (on the simulated tasks far
better than the NFMP paper's CNN, which ``c-cnmp-dcgan`` keeps) and half the ``demo`` steps (a C-CNMP step costs
several TP-CNMP steps for the scene CNN on 128 px images; docs/baselines.md has its learning curve)."""


class SpatialSoftArgmax(nn.Module):
    """Feature maps ``(B, K, H, W)`` -> ``(B, 2K)``: the expected x and then y position, in [-1, 1], of each map's
    softmax over its pixels (the keypoint layer of deep spatial autoencoders, Finn et al. 2016)."""

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = maps.shape
        weights = maps.flatten(2).softmax(-1).view(batch, channels, height, width)
        xs = torch.linspace(-1.0, 1.0, width, device=maps.device, dtype=maps.dtype)
        ys = torch.linspace(-1.0, 1.0, height, device=maps.device, dtype=maps.dtype)
        return torch.cat([(weights.sum(2) * xs).sum(-1), (weights.sum(3) * ys).sum(-1)], dim=-1)


def _dcgan_backbone() -> tuple[nn.Module, int]:
    """The NFMP paper's C-CNMP CNN: five 4x4 stride-2 convolutions (3-8-16-32-64-128 channels, no bias,
    LeakyReLU 0.2), adaptive average pooling to 4x4 and a 4x4 convolution to 128 features."""
    channels = (3, 8, 16, 32, 64, 128)
    layers: list[nn.Module] = []
    for fan_in, fan_out in zip(channels[:-1], channels[1:]):
        layers += [nn.Conv2d(fan_in, fan_out, 4, 2, 1, bias=False), nn.LeakyReLU(0.2)]
    layers += [nn.AdaptiveAvgPool2d(4), nn.Conv2d(channels[-1], 128, 4, 1, 0, bias=False), nn.Flatten()]
    return nn.Sequential(*layers), 128


def _spatial_softmax_backbone(keypoints: int = 16) -> tuple[nn.Module, int]:
    """Two stride-2 and two stride-1 convolutions (3-32-32-32-``keypoints`` channels, ReLU between) and a
    :class:`SpatialSoftArgmax`: ``2 * keypoints`` image coordinates, features that move smoothly with the objects."""
    layers = [
        nn.Conv2d(3, 32, 5, 2, 2), nn.ReLU(),
        nn.Conv2d(32, 32, 3, 2, 1), nn.ReLU(),
        nn.Conv2d(32, 32, 3, 1, 1), nn.ReLU(),
        nn.Conv2d(32, keypoints, 3, 1, 1),
        SpatialSoftArgmax(),
    ]  # fmt: skip
    return nn.Sequential(*layers), 2 * keypoints


IMAGE_BACKBONES: dict[str, Callable[[], tuple[nn.Module, int]]] = {
    "dcgan": _dcgan_backbone,
    "spatial-softmax": _spatial_softmax_backbone,
}


class ImageEncoder(nn.Module):
    """C-CNMP's scene CNN: ``(B, 3, H, W)`` in [0, 1] -> ``(B, out_dim)``.

    The input is first normalised with the buffers ``pixel_mean (3, H, W)`` and ``pixel_scale ()`` (kept in the
    checkpoint): ``(image - pixel_mean) / pixel_scale``; then the ``backbone`` of :data:`IMAGE_BACKBONES`. With
    ``dcgan`` at 128x128 pixels the pooling is the identity and this is the NFMP paper's network; any image of at
    least 32x32 pixels works.
    """

    min_size = 32

    def __init__(self, pixel_mean: torch.Tensor, pixel_scale: torch.Tensor, backbone: str = "dcgan") -> None:
        super().__init__()
        self.register_buffer("pixel_mean", pixel_mean.float().clone())
        self.register_buffer("pixel_scale", pixel_scale.float().clone().reshape(()))
        self.net, self.out_dim = IMAGE_BACKBONES[backbone]()

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net((images - self.pixel_mean) / self.pixel_scale)


def image_normalisation(images: torch.Tensor, mode: str) -> tuple[torch.Tensor, torch.Tensor]:
    """``pixel_mean (3, H, W)`` and ``pixel_scale ()`` for training images ``(N, 3, H, W)`` in [0, 1].

    ``mean-image``: the mean training image and the std of what is left, so the encoder sees only what differs
    between scenes (in the simulated tasks a box or walls a few percent of the pixels) at unit scale; ``none``:
    zero and one (the paper's raw [0, 1] input).
    """
    if mode == "none":
        return torch.zeros(images.shape[1:]), torch.ones(())
    mean = images.mean(0)
    return mean, (images - mean).std().clamp_min(1e-3)


class CNMP(nn.Module):
    """A conditional neural movement primitive over standardised trajectories.

    ``conditioner`` maps the raw conditioning of B demos ``(B, ...)`` to ``(B, cond_dim)`` (the identity for task
    parameters, :class:`ImageEncoder` for images).
    """

    def __init__(self, conditioner: nn.Module, cond_dim: int, num_joints: int, config: CNMPConfig) -> None:
        super().__init__()
        self.conditioner = conditioner
        self.encoder = SharedMLP(MLPShape(cond_dim + 1 + num_joints, config.width, config.encoder_layers - 1, config.width))
        query_dim = config.width + 1 + (cond_dim if config.condition_decoder else 0)
        self.decoder = SharedMLP(MLPShape(query_dim, config.width, config.decoder_hidden_layers, 2 * num_joints))
        self.min_std = config.min_std
        self.condition_decoder = config.condition_decoder

    def represent(self, code: torch.Tensor, obs_t: torch.Tensor, obs_q: torch.Tensor, obs_mask: torch.Tensor) -> torch.Tensor:
        """Masked mean of the encoded observations: ``code (B, cond_dim)`` (the conditioner's output),
        ``obs_t (B, O)``, ``obs_q (B, O, n)``, ``obs_mask (B, O)`` bool (at least one true per row) -> ``r (B, width)``."""
        tuples = torch.cat([code.unsqueeze(1).expand(-1, obs_t.shape[1], -1), obs_t.unsqueeze(-1), obs_q], dim=-1)
        weights = obs_mask.unsqueeze(-1).to(tuples.dtype)
        return (self.encoder(tuples) * weights).sum(1) / weights.sum(1)

    def decode(self, r: torch.Tensor, code: torch.Tensor, target_t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``r (B, width)``, ``code (B, cond_dim)`` (used with ``condition_decoder``), ``target_t (B, K)`` -> mean and
        std, each ``(B, K, n)``."""
        context = torch.cat([r, code], dim=-1) if self.condition_decoder else r
        queries = torch.cat([context.unsqueeze(1).expand(-1, target_t.shape[1], -1), target_t.unsqueeze(-1)], dim=-1)
        mean, raw_std = self.decoder(queries).chunk(2, dim=-1)
        return mean, nn.functional.softplus(raw_std) + self.min_std

    def forward(
        self, condition: torch.Tensor, obs_t: torch.Tensor, obs_q: torch.Tensor, obs_mask: torch.Tensor, target_t: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Encode ``condition (B, ...)`` with the conditioner, then :meth:`represent` and :meth:`decode`."""
        code = self.conditioner(condition)
        return self.decode(self.represent(code, obs_t, obs_q, obs_mask), code, target_t)


def gaussian_nll(mean: torch.Tensor, std: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Negative log-likelihood of ``target`` under a diagonal Gaussian, summed over joints and averaged over
    targets and demos: three ``(B, K, n)`` tensors -> a scalar."""
    z = (target - mean) / std
    return (0.5 * z**2 + std.log() + 0.5 * np.log(2 * np.pi)).sum(-1).mean()


def sample_points(
    batch: int, steps: int, max_observations: int, targets: int, observe_start: bool, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random observation and target time indices for ``batch`` demos, disjoint within each demo.

    Returns ``obs_index (B, max_observations)``, ``obs_mask (B, max_observations)`` (the first 1..max_observations
    slots of each row are true, the count uniform) and ``target_index (B, targets)``. With ``observe_start`` the
    first observation slot is always time index 0 (the start configuration) and the rest are random.
    """
    first = 1 if observe_start else 0
    order = torch.rand(batch, steps - first, generator=generator).argsort(dim=1) + first
    if observe_start:
        order = torch.cat([torch.zeros(batch, 1, dtype=order.dtype), order], dim=1)
    counts = torch.randint(1, max_observations + 1, (batch, 1), generator=generator)
    obs_mask = torch.arange(max_observations).unsqueeze(0) < counts
    return order[:, :max_observations], obs_mask, order[:, max_observations : max_observations + targets]


def validation_split(count: int, every_nth: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(train, validation)`` of ``count`` demos.

    ``max(1, count // every_nth)`` demos, spread evenly over the dataset order (the centre one of a 3x3 grid),
    are held out; a dataset of one demo is used for both.
    """
    if count == 1:
        return np.array([0]), np.array([0])
    held = max(1, count // every_nth)
    held_out = ((np.arange(held) + 0.5) * count / held).astype(int)
    return np.setdiff1d(np.arange(count), held_out), held_out


class _CNMPMethod(Method):
    """Training, model selection, prediction and checkpointing shared by the CNMP variants.

    Subclasses say what the conditioning is: :meth:`_conditioner` builds its encoder, :meth:`_dataset_condition`
    and :meth:`_predict_condition` turn a dataset or prediction inputs into the conditioner's input ``(N, ...)``.
    """

    presets: ClassVar[dict[str, CNMPConfig]] = CNMP_PRESETS
    pinned: ClassVar[dict[str, object]] = {}
    """Options a named variant fixes (e.g. the NFMP paper's definition of a baseline); other values are refused."""

    def __init__(self, config: CNMPConfig | None = None) -> None:
        super().__init__(config)
        wrong = {key: value for key, value in self.pinned.items() if getattr(self.config, key) != value}
        if wrong:
            raise ConfigError(f"{self.name} is defined by {self.pinned}; got {wrong} (use another method for those)")
        self.model: CNMP | None = None
        self.trajectory_mean = torch.zeros(0)
        self.trajectory_scale = torch.ones(0)
        self.start = torch.zeros(0)

    @abstractmethod
    def _check_dataset(self, dataset: DemonstrationSet) -> None:
        """Refuse a dataset the conditioning cannot use."""

    @abstractmethod
    def _conditioner(self) -> tuple[nn.Module, int]:
        """The conditioning encoder for the fitted dataset and its output size."""

    @abstractmethod
    def _dataset_condition(self, dataset: DemonstrationSet) -> torch.Tensor:
        """The conditioner's input for every demo of ``dataset``: ``(N, ...)``."""

    @abstractmethod
    def _predict_condition(self, scenes: np.ndarray | None, task_parameters: np.ndarray | None) -> torch.Tensor:
        """The conditioner's input for M new scenes: ``(M, ...)``."""

    def _build(self) -> None:
        conditioner, cond_dim = self._conditioner()
        self.model = CNMP(conditioner, cond_dim, len(self._fitted()["joint_names"]), self.config)

    def fit(
        self,
        dataset: DemonstrationSet,
        run_dir: Path,
        *,
        seed: int = 0,
        device: str = "cpu",
        show_progress: bool = True,
        monitor: Callable[[int, _CNMPMethod], None] | None = None,
    ) -> dict:
        """Train with the config's budget and selection (:class:`CNMPConfig`) and save into ``run_dir``.

        ``monitor(step, self)``, when given, runs every ``validate_every`` steps of the run that gives the final
        weights (and after its last step), with the model as it is at that step: the learning-curve hook of
        ``benchmarks/bench_cnmp_curves.py``. It must not train the model.

        Returns ``{"selection", "steps", "best_step", "history", "seconds", "seed", "device"}``: ``steps`` trained
        for the final weights, ``history`` the ``[step, error]`` of the training demos predicted from their start
        (mean joint error in the dataset's units, radians for joint angles). ``validation`` selection adds
        ``best_validation_error``, ``selection_steps`` (run on the split before it stopped), ``refit``,
        ``validation_demos`` and ``validation_history``.
        """
        config = self.config
        dataset = self._begin_fit(dataset, run_dir, config.trajectory_steps)
        self._check_dataset(dataset)
        started = time.perf_counter()
        target_device = resolve_device(device)
        raw = dataset.trajectories(config.trajectory_steps)  # (N, T, n)
        # Standardisation from every demo: only scale constants, no targets, reach the selection run.
        self.trajectory_mean = torch.from_numpy(raw.mean(axis=(0, 1))).float()
        self.trajectory_scale = torch.from_numpy(np.maximum(raw.std(axis=(0, 1)), _MIN_TRAJECTORY_SCALE)).float()
        self.start = torch.from_numpy(raw[:, 0].mean(axis=0)).float()
        trajectories = ((torch.from_numpy(raw).float() - self.trajectory_mean) / self.trajectory_scale).to(target_device)
        condition = self._dataset_condition(dataset).to(target_device)
        every_demo = np.arange(len(dataset))

        def error_of(index: np.ndarray) -> float:
            predicted = self._predict_tensor(condition[torch.from_numpy(index).to(target_device)], config.trajectory_steps)
            return float(joint_error(predicted, raw[index]).mean())

        history: list[list[float]] = []

        def checkpoint(step: int, last: int) -> bool:
            """Record the training demos' error (and call ``monitor``) every ``validate_every`` steps."""
            if step % config.validate_every == 0 or step == last:
                history.append([step, error_of(every_demo)])
                if monitor is not None:
                    monitor(step, self)
            return False

        self.training = {"selection": config.selection}
        if config.selection == "validation":
            steps = self._select_by_validation(trajectories, condition, error_of, seed, target_device, checkpoint, show_progress)
        else:
            steps = self._train(trajectories, condition, every_demo, config.steps, seed, target_device, checkpoint, show_progress)
        self.model = self.model.cpu().eval().requires_grad_(False)
        self.training.update(
            steps=steps, best_step=steps, history=history, seconds=time.perf_counter() - started, seed=seed, device=device
        )
        self.save(run_dir)
        return self.training

    def _select_by_validation(
        self,
        trajectories: torch.Tensor,
        condition: torch.Tensor,
        error_of: Callable[[np.ndarray], float],
        seed: int,
        device: torch.device,
        checkpoint: Callable[[int, int], bool],
        show_progress: bool,
    ) -> int:
        """The ``validation`` selection: a split run with patience, then the refit on every demo (or the split
        run's best weights). Fills the selection entries of ``self.training``; returns the final step count."""
        config = self.config
        count = len(trajectories)
        train_index, val_index = validation_split(count, config.validation_every_nth)
        validation_history: list[list[float]] = []
        best = {"error": float("inf"), "step": 0, "state": None}

        def on_step(step: int, last: int) -> bool:
            """Validate every ``validate_every`` steps; True stops the run (patience exhausted)."""
            if step % config.validate_every and step != last:
                return False
            error = error_of(val_index)
            validation_history.append([step, error])
            if error < best["error"]:
                best.update(error=error, step=step, state=copy.deepcopy(self.model.state_dict()))
            return config.patience > 0 and step - best["step"] >= config.patience * config.validate_every

        selection_steps = self._train(trajectories, condition, train_index, config.steps, seed, device, on_step, show_progress)
        refit = config.refit and len(val_index) and not np.array_equal(train_index, val_index)
        if refit:
            self._train(trajectories, condition, np.arange(count), best["step"], seed, device, checkpoint, show_progress)
        else:
            self.model.load_state_dict(best["state"])
        self.training.update(
            best_validation_error=best["error"],
            selection_steps=selection_steps,
            refit=config.refit,
            validation_demos=[self._fitted()["demo_names"][i] for i in val_index],
            validation_history=validation_history,
        )
        return best["step"]

    def _train(
        self,
        trajectories: torch.Tensor,
        condition: torch.Tensor,
        demo_index: np.ndarray,
        steps: int,
        seed: int,
        device: torch.device,
        on_step: Callable[[int, int], bool],
        show_progress: bool,
    ) -> int:
        """Build a fresh model (seeded) and train it on demos ``demo_index`` for at most ``steps`` steps.

        ``trajectories (N, T, n)`` standardised, ``condition (N, ...)`` the conditioner's inputs; ``on_step(step,
        steps)`` runs after each step and may stop the run by returning True. The learning rate follows
        ``lr_decay`` over the ``steps`` of this run. Returns the number of steps taken.
        """
        config = self.config
        torch.manual_seed(seed)
        generator = torch.Generator().manual_seed(seed)
        self._build()
        model = self.model.to(device).train()
        times = torch.linspace(0.0, 1.0, config.trajectory_steps, device=device)
        demos_available = torch.from_numpy(demo_index)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
        step = 0
        with tqdm(total=steps, desc=self.name, disable=not show_progress, unit="step") as bar:
            while step < steps:
                if config.lr_decay == "cosine":
                    fraction = config.final_lr_fraction + (1 - config.final_lr_fraction) * 0.5 * (1 + np.cos(np.pi * step / steps))
                    for group in optimizer.param_groups:
                        group["lr"] = config.lr * fraction
                step += 1
                demos = demos_available[torch.randint(len(demos_available), (config.demos_per_step,), generator=generator)]
                obs_index, obs_mask, target_index = sample_points(
                    len(demos), config.trajectory_steps, config.max_observations, config.targets_per_demo, config.observe_start, generator
                )
                demos, obs_index, obs_mask, target_index = (x.to(device) for x in (demos, obs_index, obs_mask, target_index))
                rows = demos.unsqueeze(1)
                # Demos are drawn with replacement: encode each distinct conditioning once (the scene CNN dominates).
                distinct, inverse = demos.unique(return_inverse=True)
                code = model.conditioner(condition[distinct])[inverse]
                r = model.represent(code, times[obs_index], trajectories[rows, obs_index], obs_mask)
                mean, std = model.decode(r, code, times[target_index])
                loss = gaussian_nll(mean, std, trajectories[rows, target_index])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if config.grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
                optimizer.step()
                bar.update(1)
                bar.set_postfix(nll=f"{loss.item():.3g}")
                if on_step(step, steps):
                    break
        return step

    @torch.no_grad()
    def _predict_tensor(self, condition: torch.Tensor, steps: int) -> np.ndarray:
        """Mean trajectories ``(M, steps, n)`` float64 in the dataset's units for conditioner inputs ``(M, ...)``,
        conditioned on the start configuration only."""
        model = self.model
        device = next(model.parameters()).device
        was_training = model.training
        model.eval()
        start = ((self.start - self.trajectory_mean) / self.trajectory_scale).to(device)
        times = torch.linspace(0.0, 1.0, steps, device=device)
        chunks = []
        for begin in range(0, len(condition), _PREDICT_BATCH):
            part = condition[begin : begin + _PREDICT_BATCH].to(device)
            count = len(part)
            obs_t = torch.zeros(count, 1, device=device)
            obs_q = start.expand(count, 1, -1)
            obs_mask = torch.ones(count, 1, dtype=torch.bool, device=device)
            mean, _ = model(part, obs_t, obs_q, obs_mask, times.expand(count, -1))
            chunks.append(mean.cpu() * self.trajectory_scale + self.trajectory_mean)
        model.train(was_training)
        return torch.cat(chunks).double().numpy()

    def predict(self, scenes: np.ndarray, task_parameters: np.ndarray | None, steps: int) -> np.ndarray:
        """Mean trajectories ``(M, steps, n)`` conditioned on the scenes' conditioning and the start configuration."""
        if self.model is None:
            raise RuntimeError(f"{self.name}: fit or load the method first")
        if steps < 2:
            raise ConfigError(f"steps must be >= 2, got {steps}")
        return self._predict_tensor(self._predict_condition(scenes, task_parameters), steps)

    def _tensors(self) -> dict[str, torch.Tensor]:
        tensors = {f"model.{k}": v for k, v in self.model.state_dict().items()}
        tensors.update(trajectory_mean=self.trajectory_mean, trajectory_scale=self.trajectory_scale, start=self.start)
        return tensors

    def _restore(self, tensors: dict[str, torch.Tensor], meta: dict, where: str) -> None:
        self.trajectory_mean = require_tensor(tensors, "trajectory_mean", where)
        self.trajectory_scale = require_tensor(tensors, "trajectory_scale", where)
        self.start = require_tensor(tensors, "start", where)
        self._build()
        load_module_state(self.model, tensors, "model.", where)
        self.model.eval().requires_grad_(False)


@register
class TPCNMP(_CNMPMethod):
    """CNMP conditioned on the task parameters (normalised to [-1, 1] with the training bounds)."""

    name = "tp-cnmp"

    def _check_dataset(self, dataset: DemonstrationSet) -> None:
        require_task_parameters(dataset, self.name)

    def _conditioner(self) -> tuple[nn.Module, int]:
        return nn.Identity(), len(self._fitted()["task_parameter_bounds"])

    def _normalised(self, values: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(normalise_task_parameters(values, self._fitted()["task_parameter_bounds"])).float()

    def _dataset_condition(self, dataset: DemonstrationSet) -> torch.Tensor:
        return self._normalised(dataset.task_parameter_matrix())

    def _predict_condition(self, scenes: np.ndarray | None, task_parameters: np.ndarray | None) -> torch.Tensor:
        return self._normalised(self._check_task_parameters(task_parameters, scenes))


@register
class TPCNMPEncoderOnly(TPCNMP):
    """TP-CNMP as the NFMP paper defines it: the task parameters in the encoder observations only, never in the
    decoder's target queries."""

    name = "tp-cnmp-encoder"
    pinned: ClassVar[dict[str, object]] = {"condition_decoder": False}
    presets: ClassVar[dict[str, CNMPConfig]] = pinned_presets(CNMP_PRESETS, pinned)


@register
class CCNMP(_CNMPMethod):
    """CNMP conditioned on a CNN embedding of the scene image, trained end to end."""

    name = "c-cnmp"
    presets: ClassVar[dict[str, CNMPConfig]] = CCNMP_PRESETS

    def __init__(self, config: CNMPConfig | None = None) -> None:
        super().__init__(config)
        self.pixel_mean: torch.Tensor | None = None
        self.pixel_scale: torch.Tensor | None = None

    def _check_dataset(self, dataset: DemonstrationSet) -> None:
        if dataset.scene_modality != "rgb":
            raise DatasetError("training dataset", f"{self.name} reads RGB images, not {dataset.scene_modality!r} scenes")
        height, width = dataset.demos[0].scene.shape[:2]
        if min(height, width) < ImageEncoder.min_size:
            raise DatasetError(
                "training dataset",
                f"c-cnmp needs images of at least {ImageEncoder.min_size}x{ImageEncoder.min_size} pixels, got {width}x{height}",
            )

    def _conditioner(self) -> tuple[nn.Module, int]:
        if self.pixel_mean is None:  # restoring: the checkpoint's buffers replace these
            height, width, channels = self._fitted()["scene_signature"]
            self.pixel_mean, self.pixel_scale = torch.zeros(channels, height, width), torch.ones(())
        encoder = ImageEncoder(self.pixel_mean, self.pixel_scale, self.config.image_encoder)
        return encoder, encoder.out_dim

    def _dataset_condition(self, dataset: DemonstrationSet) -> torch.Tensor:
        images = _images(dataset.scenes())
        self.pixel_mean, self.pixel_scale = image_normalisation(images, self.config.image_normalisation)
        return images

    def _predict_condition(self, scenes: np.ndarray | None, task_parameters: np.ndarray | None) -> torch.Tensor:
        return _images(self._stacked_scenes(scenes))


@register
class CCNMPPaperEncoder(CCNMP):
    """C-CNMP as the NFMP paper defines it: its DCGAN-style scene CNN, the image code in the encoder only."""

    name = "c-cnmp-dcgan"
    pinned: ClassVar[dict[str, object]] = {"image_encoder": "dcgan", "condition_decoder": False}
    presets: ClassVar[dict[str, CNMPConfig]] = pinned_presets(CCNMP_PRESETS, pinned)


def _images(scenes: np.ndarray) -> torch.Tensor:
    """``(N, H, W, 3)`` uint8 -> ``(N, 3, H, W)`` float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(scenes)).permute(0, 3, 1, 2).float() / 255.0
