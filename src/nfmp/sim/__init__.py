"""The simulated benchmark (the paper's experiments A, peg-in-hole, B, wall avoidance, and C, pick and place
around a wall) on PyBullet.

``nfmp.sim`` knows nothing of neural networks: it generates ordinary nfmp datasets (:func:`generate_dataset`)
and replays joint trajectories, or tool positions turned into joints by IK, to judge success
(:func:`execute_trajectories`). PyBullet and the robot models
come from the ``sim`` extra (``pip install 'nfmp[sim]'``); importing this package and
:mod:`nfmp.sim.commands` does not need them, using the simulator does.
"""

from __future__ import annotations

_LAZY = {
    "generate_dataset": "nfmp.sim.generate",
    "generate": "nfmp.sim.generate",
    "execute_trajectories": "nfmp.sim.execute",
    "load_trajectories": "nfmp.sim.execute",
    "get_task": "nfmp.sim.tasks",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'nfmp.sim' has no attribute {name!r}")


__all__ = list(_LAZY)
