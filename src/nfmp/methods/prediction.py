"""What every method's :meth:`~nfmp.methods.base.Method.predict` returns: :class:`MethodPrediction`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from nfmp.kinematics.tool_space import JointMotion, ToolSpace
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
        tool_motion: for a method fitted in tool space, the predicted tool paths of :attr:`trajectories` and the
            inverse kinematics' residual of every row (:class:`nfmp.kinematics.tool_space.JointMotion`).
        tool_modes: the same for every solution of every scene, in order (``sum K_i`` rows, as
            :func:`nfmp.predictions.every_mode` lists them).
    """

    trajectories: np.ndarray
    times: np.ndarray
    solutions: list[MotionSolutions]
    tto: TTOResult | None = None
    verdict: Verdict | None = None
    tool_motion: JointMotion | None = None
    tool_modes: JointMotion | None = None

    def in_joints(self, tool_space: ToolSpace) -> MethodPrediction:
        """This prediction of tool paths (``(M, T, 9)``, every solution too) as joint trajectories by inverse
        kinematics (:meth:`ToolSpace.joint_motion`); every solution keeps its cost, the best is each scene's first."""
        every = tool_space.joint_motion(np.concatenate([s.trajectories for s in self.solutions]))
        firsts = np.cumsum([0] + [len(s.costs) for s in self.solutions])
        best = JointMotion(*(getattr(every, field.name)[firsts[:-1]] for field in dataclasses.fields(JointMotion)))
        solutions = [MotionSolutions(every.joints[a:b], s.costs) for a, b, s in zip(firsts[:-1], firsts[1:], self.solutions)]
        return MethodPrediction(best.joints, self.times, solutions, self.tto, self.verdict, best, every)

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
