"""What every method's :meth:`~nfmp.methods.base.Method.predict` returns: :class:`MethodPrediction`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nfmp.motions import MotionSolutions
from nfmp.ood import Verdict
from nfmp.tto import TTOResult


@dataclass(frozen=True)
class MethodPrediction:
    """A method's motions for M scenes.

    Attributes:
        trajectories: ``(M, T, n)`` float64, the best (lowest-cost) trajectory of each scene at ``times``, in the
            dataset's units.
        times: ``(T,)`` in [0, 1].
        solutions: per scene every trajectory the method gives, best first, with its cost
            (:class:`nfmp.motions.MotionSolutions`; a single-valued method gives one, of cost 0).
        tto: the test-time optimisation outcome (embeddings, hull weights, reconstruction errors), for a method
            that optimises on the scene (NFMP); ``None`` otherwise.
        verdict: the out-of-distribution flag of each scene (:class:`nfmp.ood.Verdict`), for a method that judges
            scenes and a run that is calibrated; ``None`` otherwise.
    """

    trajectories: np.ndarray
    times: np.ndarray
    solutions: list[MotionSolutions]
    tto: TTOResult | None = None
    verdict: Verdict | None = None

    @classmethod
    def single_valued(cls, trajectories: np.ndarray) -> MethodPrediction:
        """The prediction of a method that gives one trajectory per scene: ``trajectories (M, T, n)`` on
        ``linspace(0, 1, T)``, each its scene's only solution."""
        solutions = [MotionSolutions(trajectory[None], np.zeros(1)) for trajectory in trajectories]
        return cls(trajectories, np.linspace(0.0, 1.0, trajectories.shape[1]), solutions)

    @property
    def in_distribution(self) -> np.ndarray | None:
        """``(M,)`` bool, the scenes that pass the out-of-distribution checks, or ``None`` without a verdict."""
        return None if self.verdict is None else self.verdict.in_distribution
