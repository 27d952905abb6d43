"""A run's training in a recording: the loss curves of ``log.jsonl`` as ``training/loss/<term>`` on the
``train_step`` timeline, and the scenes reconstructed along the straight line between two training embeddings (the
paper's interpolation figure) as ``training/interpolation``, one frame per step of the ``interpolation`` timeline."""

from __future__ import annotations

import numpy as np

from nfmp.view import require_rerun
from nfmp.view.content import ViewContent
from nfmp.view.scenes import log_observation, log_series

TRAIN_TIMELINE = "train_step"
INTERPOLATION_TIMELINE = "interpolation"
NOT_LOSSES = ("step", "step_s", "open_bands")
"""``log.jsonl`` fields that are not loss terms."""


def loss_terms(log: list[dict]) -> list[str]:
    """The numeric fields of the log's rows that are loss terms, in the order of the first row."""
    return [key for key, value in log[0].items() if key not in NOT_LOSSES and isinstance(value, (int, float))] if log else []


def log_training(rec, content: ViewContent) -> None:
    """Log ``content``'s loss curves and interpolation (where it has them) to the recording stream ``rec``."""
    rr = require_rerun()
    log = content.log
    if log:
        steps = np.array([row["step"] for row in log], dtype=np.int64)
        for term in loss_terms(log):
            values = np.array([float(row.get(term, np.nan)) for row in log])
            log_series(rec, f"training/loss/{term}", TRAIN_TIMELINE, steps, values, [term])
    if content.interpolation:
        first, last = content.interpolation_between
        rec.log("training/interpolation/between", rr.TextDocument(f"from {first} to {last}, {len(content.interpolation)} frames"), static=True)
        for k, scene in enumerate(content.interpolation):
            rec.set_time(INTERPOLATION_TIMELINE, sequence=k)
            log_observation(rec, "training", "interpolation", scene, content.scene_modality, static=False)
        rec.reset_time()
