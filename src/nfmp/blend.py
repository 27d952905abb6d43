"""The ``blend`` objective of test-time optimisation (:mod:`nfmp.tto`): the convex blend of the training embeddings'
rendered scenes closest to a scene, both blurred, solved exactly by non-negative least squares.

A box between two training positions is not drawn by any hull embedding, nor by a blend of sharp renders, but a
blend of blurred renders shifts the blur's centre (BENCHMARKS.md, "Precision of peg-in-hole"); it still leans towards
the nearest demonstration, which the ``centroid`` objective does not (:mod:`nfmp.scenes.centroid`).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import nnls

from nfmp.config import TTOConfig
from nfmp.device import precision_context
from nfmp.model import NFMP
from nfmp.scenes.batch import SceneBatch
from nfmp.scenes.chromaticity import blend_values

BLEND_SUM_WEIGHT = 10.0
"""Weight of the sum-to-one row of the blend's non-negative least squares, relative to the mean norm of the
basis' columns: a weight sum off by 1 % costs as much as a tenth of a whole scene left unexplained, so the
solution sums to 1 within about 1e-4 before it is normalised."""


def blend_basis(model: NFMP, scenes: SceneBatch, config: TTOConfig) -> torch.Tensor:
    """The ``blend`` objective's basis ``(N_train, F)`` float64: each training embedding's scene, rendered on the
    whole sample grid of the first of ``scenes`` (any scene the model takes) and turned into features by
    ``modality.blend_features`` (blur ``config.blur``). Computed once per model and scene size, and reused for
    every scene (:class:`nfmp.replan.Replanner` keeps it)."""
    modality = scenes.modality
    modality.require_blendable()
    codes = model.embeddings.detach()
    coords, _ = scenes.bank.everything(0)
    with torch.no_grad(), precision_context(codes.device, config.precision, "tto.precision")():
        values = torch.cat([render_field(model, coords.to(codes.device), code[None]) for code in codes])
    return modality.blend_features(blend_values(values.float(), config.features, modality.name), scenes.signature, config.blur).double().cpu()


def render_field(model: NFMP, coords: torch.Tensor, embedding: torch.Tensor, chunk: int = 16384) -> torch.Tensor:
    """The scene field at ``coords (1, P, d)`` for one ``embedding (1, k)``: ``(1, P, c)``, ``chunk`` samples at a time."""
    return torch.cat([model.scene(coords[:, start : start + chunk], embedding)[0] for start in range(0, coords.shape[1], chunk)], dim=1)


def blend_weights(basis: np.ndarray, target: np.ndarray, allowed: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Convex weights ``(N,)`` whose blend of ``basis (N, F)`` rows is closest to ``target (F,)`` in least
    squares, only the ``allowed (N,)`` rows taking weight (default all), and the mean squared error of that blend.

    Non-negative least squares (Lawson-Hanson, exact) with the sum-to-one constraint as an extra row of weight
    :data:`BLEND_SUM_WEIGHT`, then normalised.
    """
    allowed = np.ones(len(basis), bool) if allowed is None else np.asarray(allowed, bool)
    columns = basis[allowed].T
    row = BLEND_SUM_WEIGHT * float(np.linalg.norm(columns, axis=0).mean())
    solution, _ = nnls(np.vstack([columns, np.full((1, columns.shape[1]), row)]), np.append(target, row), maxiter=50 * columns.shape[1])
    weights = np.zeros(len(basis))
    weights[allowed] = solution / solution.sum() if solution.sum() > 0 else 1.0 / allowed.sum()
    return weights, float(((weights @ basis - target) ** 2).mean())
