"""The oracle hull of the benchmarks: the best any test-time optimisation on the scene could do with a motion field.

Not part of prediction: it fits the hull weights to the *known* motion, which only a benchmark has.
"""

from __future__ import annotations

import numpy as np
import torch

from nfmp.model import NFMP


def fit_hull_to_motion(model: NFMP, target: np.ndarray, steps: int = 400, lr: float = 0.05) -> torch.Tensor:
    """Convex-hull embeddings ``(M, k)`` whose decoded motion best fits known motions ``target (M, T, n)`` (mean
    squared error in the dataset's units, Adam from the mean of the training embeddings).

    The **oracle hull** of the benchmarks: how well any test-time optimisation on the scene could do with this
    motion field, had it found the right weights.
    """
    codes = model.embeddings.detach()
    goal = torch.from_numpy(np.asarray(target)).float().to(codes.device)
    logits = torch.zeros(len(goal), len(codes), device=codes.device, requires_grad=True)
    optimizer = torch.optim.Adam([logits], lr=lr)
    times = torch.linspace(0, 1, goal.shape[1], device=codes.device).expand(len(goal), -1)
    for _ in range(steps):
        loss = ((model.motion_field(times, torch.softmax(logits, 1) @ codes) - goal) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return torch.softmax(logits, 1).detach() @ codes
