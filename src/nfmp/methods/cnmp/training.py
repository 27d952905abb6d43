"""How a CNMP baseline is trained: random observation and target points of the demos, the Gaussian negative
log-likelihood, the training loop and the ``validation`` model selection (:class:`CNMPTrainer`)."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from nfmp.methods.cnmp.config import CNMPConfig
from nfmp.methods.cnmp.network import CNMP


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


@dataclass
class Selection:
    """The outcome of :meth:`CNMPTrainer.select_by_validation`.

    Attributes:
        best_step: the step count of the best validation error (the final weights' step count).
        best_error: that error.
        selection_steps: the steps the split run trained before it stopped.
        validation_index: ``(V,)`` the held-out demos.
        history: ``[step, error]`` of every validation.
    """

    best_step: int
    best_error: float
    selection_steps: int
    validation_index: np.ndarray
    history: list[list[float]]


class CNMPTrainer:
    """Trains fresh CNMP networks on the standardised trajectories of a dataset.

    ``build()`` makes a fresh network (the method's, which it keeps); ``trajectories (N, T, n)`` are standardised,
    ``condition (N, ...)`` the conditioner's inputs, both on ``device``. Every run of :meth:`train` starts from
    ``seed``; ``name`` labels the progress bar.

    Attributes:
        model: the network of the last run of :meth:`train`.
    """

    def __init__(
        self,
        config: CNMPConfig,
        build: Callable[[], CNMP],
        trajectories: torch.Tensor,
        condition: torch.Tensor,
        seed: int,
        device: torch.device,
        name: str,
        show_progress: bool,
    ) -> None:
        self.config = config
        self.build = build
        self.trajectories = trajectories
        self.condition = condition
        self.seed = seed
        self.device = device
        self.name = name
        self.show_progress = show_progress
        self.model: CNMP | None = None

    def train(self, demo_index: np.ndarray, steps: int, on_step: Callable[[int, int], bool]) -> int:
        """Build a fresh model (seeded) and train it on demos ``demo_index`` for at most ``steps`` steps.

        ``on_step(step, steps)`` runs after each step and may stop the run by returning True. The learning rate
        follows ``lr_decay`` over the ``steps`` of this run. Returns the number of steps taken.
        """
        config, device, trajectories, condition = self.config, self.device, self.trajectories, self.condition
        torch.manual_seed(self.seed)
        generator = torch.Generator().manual_seed(self.seed)
        self.model = self.build()
        model = self.model.to(device).train()
        times = torch.linspace(0.0, 1.0, config.trajectory_steps, device=device)
        demos_available = torch.from_numpy(demo_index)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
        step = 0
        with tqdm(total=steps, desc=self.name, disable=not self.show_progress, unit="step") as bar:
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

    def select_by_validation(self, error_of: Callable[[np.ndarray], float], checkpoint: Callable[[int, int], bool]) -> Selection:
        """The ``validation`` selection: a run on the split with patience (``error_of(index)``: the error of the
        demos ``index`` predicted by :attr:`model` as it is), then the refit on every demo (``checkpoint`` runs
        after each of its steps) or the split run's best weights."""
        config = self.config
        count = len(self.trajectories)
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

        selection_steps = self.train(train_index, config.steps, on_step)
        refit = config.refit and len(val_index) and not np.array_equal(train_index, val_index)
        if refit:
            self.train(np.arange(count), best["step"], checkpoint)
        else:
            self.model.load_state_dict(best["state"])
        return Selection(best["step"], best["error"], selection_steps, val_index, validation_history)
