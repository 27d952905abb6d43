"""The implicit motion field (modality ``implicit``): ``G_z(q, t) -> cost``, zero on every demonstrated trajectory of a
scene and growing with the distance to them, so that one scene can have several right motions (around either end
of a wall).

The field is the generic template + deformation field (:class:`nfmp.fields.DeformedTemplateField`) over
``(q, t)``: a template shared by all scenes, a low-band deformation whose weights the embedding's hypernetwork
gives. Its inputs are normalised to the workspace box of the training trajectories (``low``/``high`` buffers) and
``2 t - 1``; its output is the cost divided by ``clip``.

A trajectory is found by minimising the cost along a discretised path (:meth:`ImplicitMotion.decode`); where the
minimisation starts chooses the mode. The default starts are the trajectories of the training scenes most like the
new one (kept in the ``start_paths`` buffer, with the scene of each in ``start_scene``): a training scene is scored
by the largest cost its trajectories have under the new scene's field, and the trajectories of a scene whose
demonstrations lie in the new scene's valleys cover every mode. The distinct results are the modes, best first,
each with its mean cost. Settings: :class:`ImplicitOptions`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from scipy.spatial import cKDTree

from nfmp.config import MotionOptions
from nfmp.data import resample_trajectory
from nfmp.errors import ConfigError
from nfmp.fields import ALL_BANDS, BandMask, DeformedTemplateField, FieldConfig
from nfmp.motions.base import MotionModality, MotionSolutions

if TYPE_CHECKING:
    from nfmp.config import ModelConfig, TrainConfig
    from nfmp.data import Trajectory


@dataclass(frozen=True)
class ImplicitOptions(MotionOptions):
    """``model.motion`` of the implicit motion field (``name = "implicit"``): its deformation (its template is
    sized by ``model.motion_field``), its training targets and how a trajectory is extracted from it. Distances are in the dataset's
    units (m for positions, rad for joints).

    Targets: the cost of a point ``(q, t)`` of a scene is its distance in ``(q, time_scale * t)`` to the nearest
    point of any demonstrated trajectory of that scene, clipped at ``clip`` (larger than any start path's cost, so
    that extraction always has a gradient). ``samples_per_scene`` points per scene are drawn once: a share
    ``near_share`` near the demonstrations (a demonstrated point plus Gaussian noise of a scale drawn from
    ``noise_scales``, and ``time_noise`` in normalised time), the rest uniform over the workspace box of the
    dataset; each training step fits
    ``points_per_step`` of them per scene. ``deformation_weight`` weighs the mean squared deformation of ``(q, t)``.

    Extraction: from starting trajectories (default: every trajectory of the ``start_scenes`` training scenes most
    like the new one, those whose trajectories cost least under its field, no two within ``mode_distance``; or the
    user's), ``extract_steps`` Adam steps with a learning rate decaying from ``extract_lr`` to 1 % of it minimise
    the mean cost along the path plus ``smoothness`` x the mean squared velocity; results within ``mode_distance``
    (the largest per-step distance) of a better one are the same mode. ``hold_start`` keeps the first row of each
    starting trajectory where it is (a robot starts where it stands: at the demonstrations' start, or the first row
    of the user's ``init``); without it the start moves too, and where the demonstrations begin slowly the field's
    valley at ``t = 0`` runs along their first motion, so the start can slide several cm along it.
    """

    name: str = "implicit"
    deformation: FieldConfig = FieldConfig(64, 2, 2)
    time_scale: float = 2.0
    clip: float = 0.3
    noise_scales: tuple[float, ...] = (0.003, 0.01, 0.04)
    time_noise: float = 0.01
    samples_per_scene: int = 20000
    near_share: float = 0.7
    points_per_trajectory: int = 2000
    points_per_step: int = 2048
    deformation_weight: float = 1e-2
    start_scenes: int = 1
    extract_steps: int = 150
    extract_lr: float = 0.02
    smoothness: float = 1e-2
    mode_distance: float = 0.05
    hold_start: bool = True

    def problems(self) -> list[str]:
        """What is wrong with these values, in words (empty when nothing is)."""
        checks = [
            (self.time_scale > 0 and self.clip > 0, "time_scale and clip must be positive"),
            (len(self.noise_scales) >= 1 and all(s > 0 for s in self.noise_scales), "noise_scales must be one or more positive numbers"),
            (self.time_noise >= 0 and self.smoothness >= 0 and self.deformation_weight >= 0, "time_noise, smoothness, deformation_weight must be >= 0"),
            (0 <= self.near_share <= 1, "near_share must be in [0, 1]"),
            (self.samples_per_scene >= 2 and self.points_per_trajectory >= 2 and self.points_per_step >= 1, "samples_per_scene, points_per_trajectory (>= 2), points_per_step must be positive"),
            (self.start_scenes >= 1 and self.extract_steps >= 1 and self.extract_lr > 0 and self.mode_distance > 0, "start_scenes, extract_steps, extract_lr, mode_distance must be positive"),
        ]
        problems = [f"model.motion: {message}" for ok, message in checks if not ok]
        return problems + self.deformation.problems("model.motion.deformation")


@dataclass
class ImplicitTargets:
    """Field samples of every training scene, drawn once.

    Attributes:
        coords: ``(N, P, n + 1)`` normalised ``(q, t)`` of P samples per scene.
        costs: ``(N, P)`` their target cost divided by ``clip``, in [0, 1].
    """

    coords: torch.Tensor
    costs: torch.Tensor


def distance_costs(points: np.ndarray, trajectories: list[np.ndarray], time_scale: float, clip: float) -> np.ndarray:
    """The target cost of ``points (P, n + 1)`` (``q`` then ``t``): the distance in ``(q, time_scale * t)`` to the
    nearest of the points ``(T_i, n)`` of ``trajectories`` (evenly spaced in [0, 1]), clipped at ``clip``: ``(P,)``."""
    tree = cKDTree(np.concatenate([_scaled(path, time_scale) for path in trajectories]))
    lifted = np.concatenate([points[:, :-1], time_scale * points[:, -1:]], axis=1)
    return np.minimum(tree.query(lifted)[0], clip)


def _scaled(path: np.ndarray, time_scale: float) -> np.ndarray:
    """``(T, n)`` samples evenly spaced in time -> ``(T, n + 1)`` points ``(q, time_scale * t)``."""
    return np.concatenate([path, time_scale * np.linspace(0.0, 1.0, len(path))[:, None]], axis=1)


class ImplicitMotion(MotionModality):
    """``(q, t)`` and an embedding -> the cost of being at ``q`` at normalised time ``t`` in that scene.

    Buffers (set by :meth:`prepare`): ``low``, ``high`` ``(n,)`` the workspace box, ``start_paths`` ``(S, T0, n)``
    every training trajectory at the training resolution (the default starts of extraction) and ``start_scene``
    ``(S,)`` the training scene of each.
    """

    name = "implicit"
    options = ImplicitOptions

    def __init__(self, motion_dim: int, embedding_dim: int, config: ModelConfig) -> None:
        super().__init__(motion_dim, embedding_dim, config)
        self.settings: ImplicitOptions = config.motion
        self.field = DeformedTemplateField(motion_dim + 1, 1, embedding_dim, config.motion_field, self.settings.deformation, config.hyper)
        self.register_buffer("low", -torch.ones(motion_dim))
        self.register_buffer("high", torch.ones(motion_dim))
        self.register_buffer("start_paths", torch.zeros(0, 2, motion_dim))
        self.register_buffer("start_scene", torch.zeros(0, dtype=torch.long))

    @property
    def bands(self) -> int:
        return self.field.bands

    def size_buffers(self, state: dict[str, torch.Tensor]) -> None:
        for name in ("start_paths", "start_scene"):
            if name in state:
                setattr(self, name, torch.empty_like(state[name], device=self.low.device))

    def normalised(self, q: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``q (..., n)`` in dataset units and ``t (...)`` in [0, 1] -> field coordinates ``(..., n + 1)``."""
        return torch.cat([2 * (q - self.low) / (self.high - self.low) - 1, (2 * t - 1).unsqueeze(-1)], dim=-1)

    def cost(self, q: torch.Tensor, t: torch.Tensor, z: torch.Tensor, mask: BandMask = ALL_BANDS) -> torch.Tensor:
        """The field's cost (dataset units) at ``q (B, P, n)``, ``t (B, P)`` for embeddings ``z (B, k)``: ``(B, P)``."""
        return self.settings.clip * self.field(self.normalised(q, t), z, mask)[0].squeeze(-1)

    def prepare(self, groups: list[list[Trajectory]], train: TrainConfig, device: torch.device) -> ImplicitTargets:
        """Set the workspace box and the start paths; draw every scene's samples and their distance costs."""
        settings, n = self.settings, self.motion_dim
        dense = [[t.resampled(settings.points_per_trajectory) for t in group] for group in groups]
        values = np.concatenate([path for group in dense for path in group])
        low, high = values.min(axis=0), values.max(axis=0)
        margin = np.maximum(0.1 * (high - low), max(settings.noise_scales))
        low, high = low - margin, high + margin
        self.low.copy_(torch.from_numpy(low).float())
        self.high.copy_(torch.from_numpy(high).float())
        self.start_paths = torch.from_numpy(np.stack([t.resampled(train.trajectory_steps) for group in groups for t in group])).float().to(self.low.device)
        self.start_scene = torch.tensor([scene for scene, group in enumerate(groups) for _ in group], dtype=torch.long, device=self.low.device)

        rng = np.random.default_rng(train.seed)
        coords, costs = [], []
        for group in dense:
            points = _scene_samples(group, low, high, settings, rng)
            costs.append(distance_costs(points, group, settings.time_scale, settings.clip) / settings.clip)
            coords.append(self.normalised(torch.from_numpy(points[:, :n]).float(), torch.from_numpy(points[:, n]).float()))
        return ImplicitTargets(torch.stack(coords).to(device), torch.from_numpy(np.stack(costs)).float().to(device))

    def loss(
        self, z: torch.Tensor, targets: ImplicitTargets, scene_index: torch.Tensor, mask: BandMask, generator: torch.Generator
    ) -> torch.Tensor:
        """Mean squared error of the cost (in units of ``clip``) at ``points_per_step`` samples of each scene of the
        batch, plus ``deformation_weight`` x the mean squared deformation."""
        count = targets.coords.shape[1]
        rows = torch.randint(count, (len(scene_index), self.settings.points_per_step), generator=generator).to(scene_index.device)
        coords = targets.coords[scene_index.unsqueeze(1), rows]
        predicted, offsets = self.field(coords, z, mask)
        fit = ((predicted.squeeze(-1) - targets.costs[scene_index.unsqueeze(1), rows]) ** 2).mean()
        return fit + self.settings.deformation_weight * (offsets**2).sum(-1).mean()

    def decode(self, z: torch.Tensor, steps: int, init: np.ndarray | None = None) -> list[MotionSolutions]:
        """Every distinct mode of each of ``z (M, k)``, best first, as trajectories at ``steps`` times with their
        mean cost; ``init (M, steps, n)``: one starting trajectory per scene instead of the default starts."""
        if steps < 2:
            raise ConfigError(f"need at least 2 time steps, got {steps}")
        if init is not None:
            init = np.asarray(init, dtype=np.float64)
            if init.shape != (len(z), steps, self.motion_dim) or not np.isfinite(init).all():
                raise ConfigError(f"init must be finite starting trajectories of shape {(len(z), steps, self.motion_dim)}, got {init.shape}")
        times = torch.linspace(0.0, 1.0, steps, device=z.device)
        candidates = self.start_candidates(times) if init is None else None
        solutions = []
        for index in range(len(z)):
            embedding = z[index : index + 1]
            if candidates is None:
                starts = torch.from_numpy(init[index : index + 1]).float().to(z.device)
            else:
                starts = self.default_starts(embedding, times, candidates)
            paths, costs = self.extract(starts, embedding, times)
            solutions.append(_modes(paths, costs, self.settings.mode_distance))
        return solutions

    def extract(self, starts: torch.Tensor, z: torch.Tensor, times: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """Minimise the cost along ``starts (K, T, n)`` for one embedding ``z (1, k)`` at ``times (T,)``: the paths
        ``(K, T, n)`` and their mean costs ``(K,)``; with ``hold_start`` the first row of each stays fixed."""
        settings = self.settings
        held = starts[:, :1].detach() if settings.hold_start else starts[:, :0].detach()
        free = starts[:, held.shape[1] :].detach().clone().requires_grad_(True)
        optimiser = torch.optim.Adam([free], lr=settings.extract_lr)
        decay = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, settings.extract_steps, eta_min=0.01 * settings.extract_lr)
        embedding = z.expand(len(starts), -1)
        grid = times.expand(len(starts), -1)
        with torch.enable_grad():
            for _ in range(settings.extract_steps):
                paths = torch.cat([held, free], dim=1)
                velocity = (paths[:, 1:] - paths[:, :-1]) * (len(times) - 1)
                objective = self.cost(paths, grid, embedding).mean(1) + settings.smoothness * (velocity**2).sum(-1).mean(1)
                optimiser.zero_grad(set_to_none=True)
                objective.sum().backward()
                optimiser.step()
                decay.step()
        with torch.no_grad():
            paths = torch.cat([held, free], dim=1)
            costs = self.cost(paths, grid, embedding).mean(1)
        return paths.detach().cpu().double().numpy(), costs.cpu().double().numpy()

    def start_candidates(self, times: torch.Tensor) -> torch.Tensor:
        """Every training trajectory (``start_paths``) resampled at ``times (T,)``: ``(S, T, n)``."""
        stored = self.start_paths.cpu().double().numpy()
        source = np.linspace(0.0, 1.0, stored.shape[1])
        resampled = np.stack([resample_trajectory(source, path, len(times)) for path in stored])
        return torch.from_numpy(resampled).float().to(times.device)

    def default_starts(self, z: torch.Tensor, times: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """Of the :meth:`start_candidates` ``(S, T, n)`` at ``times``, the trajectories ``(K, T, n)`` of the
        ``start_scenes`` training scenes most like ``z (1, k)``: scored by the largest mean cost of their
        trajectories under ``z``, lowest first; a trajectory within ``mode_distance`` of one already taken is
        skipped."""
        with torch.no_grad():
            costs = self.cost(candidates, times.expand(len(candidates), -1), z.expand(len(candidates), -1)).mean(1).cpu()
        scenes = self.start_scene.cpu()
        score = torch.zeros(int(scenes.max()) + 1).scatter_reduce(0, scenes, costs, "amax", include_self=False)
        alike = set(torch.argsort(score)[: self.settings.start_scenes].tolist())
        chosen: list[int] = []
        for index in sorted((i for i in range(len(candidates)) if int(scenes[i]) in alike), key=lambda i: float(costs[i])):
            if all(_largest_step_distance(candidates[index], candidates[c]) > self.settings.mode_distance for c in chosen):
                chosen.append(index)
        return candidates[chosen]


def _scene_samples(paths: list[np.ndarray], low: np.ndarray, high: np.ndarray, settings: ImplicitOptions, rng: np.random.Generator) -> np.ndarray:
    """``(samples_per_scene, n + 1)`` points ``(q, t)``: a share ``near_share`` near the scene's ``paths`` (each
    ``(T, n)`` evenly spaced in time), the rest uniform in the box ``[low, high] x [0, 1]``."""
    count = settings.samples_per_scene
    near, n = round(settings.near_share * count), paths[0].shape[1]
    points = np.concatenate([_scaled(path, 1.0) for path in paths])
    picked = points[rng.integers(len(points), size=near)]
    scales = rng.choice(np.asarray(settings.noise_scales), size=(near, 1))
    picked[:, :n] += scales * rng.standard_normal((near, n))
    picked[:, n] = np.clip(picked[:, n] + settings.time_noise * rng.standard_normal(near), 0.0, 1.0)
    uniform = np.concatenate([rng.uniform(low, high, size=(count - near, n)), rng.uniform(0.0, 1.0, size=(count - near, 1))], axis=1)
    return np.concatenate([picked, uniform])


def _largest_step_distance(a: torch.Tensor | np.ndarray, b: torch.Tensor | np.ndarray) -> float:
    """The largest distance between two paths ``(T, n)`` at the same time step."""
    return float(((a - b) ** 2).sum(-1).max() ** 0.5)


def _modes(paths: np.ndarray, costs: np.ndarray, distance: float) -> MotionSolutions:
    """The distinct modes among ``paths (K, T, n)``, best first: a path within ``distance`` (largest per-step
    distance) of a better one is the same mode."""
    kept: list[int] = []
    for index in np.argsort(costs, kind="stable"):
        if all(_largest_step_distance(paths[index], paths[k]) > distance for k in kept):
            kept.append(int(index))
    return MotionSolutions(paths[kept], costs[kept])
