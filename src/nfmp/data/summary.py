"""What a fitted model remembers about the dataset it was fitted on: :class:`DatasetSummary` (torch-free).

Every method stores it in its run folder's metadata (the ``dataset`` entry of ``model.safetensors`` and
``run.json``) as the plain JSON of :meth:`DatasetSummary.to_dict`, and reads it back with
:meth:`DatasetSummary.from_dict`, which refuses malformed data naming the entry at fault.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from nfmp.errors import CheckpointError


@dataclass(frozen=True)
class DatasetSummary:
    """The facts about a :class:`nfmp.data.DemonstrationSet` a fitted model must remember.

    The fields hold JSON values (lists, not tuples), as they are stored; treat them as read-only.

    Attributes:
        task: the dataset's task name.
        scene_modality: the name of its scene modality (:data:`nfmp.scenes.SCENE_MODALITIES`; its codec reads the files).
        joint_names: one name per trajectory column.
        units: unit of the trajectory values (``rad``, ``m``).
        scene_signature: what the scene modality remembers of the training observations
            (:meth:`nfmp.scenes.SceneModality.signature`, e.g. ``[H, W, 3]`` for RGB).
        demo_names: the training demos, in training order.
        trajectory_steps: the time resolution the method was fitted at.
        task_parameter_bounds: ``{name: [low, high]}``, in the dataset's order (empty: none declared).
        joint_limits: ``{joint: [low, high]}`` (empty: none declared; :mod:`nfmp.safety`).
        max_joint_step: the largest change of any joint per step of a 100-row trajectory (``None``: none declared).
    """

    task: str
    scene_modality: str
    joint_names: list[str]
    units: str
    scene_signature: list
    demo_names: list[str]
    trajectory_steps: int
    task_parameter_bounds: dict[str, list[float]]
    joint_limits: dict[str, list[float]] = field(default_factory=dict)
    max_joint_step: float | None = None

    @classmethod
    def of(cls, dataset: Any, trajectory_steps: int) -> DatasetSummary:
        """The summary of a :class:`nfmp.data.DemonstrationSet` fitted at ``trajectory_steps``."""
        return cls(
            task=dataset.task,
            scene_modality=dataset.scene_modality,
            joint_names=dataset.joint_names,
            units=dataset.units,
            scene_signature=dataset.codec.signature(dataset.demos[0].scene),
            demo_names=[d.name for d in dataset.demos],
            trajectory_steps=trajectory_steps,
            task_parameter_bounds={k: list(v) for k, v in dataset.task_parameter_bounds.items()},
            joint_limits={k: list(v) for k, v in dataset.joint_limits.items()},
            max_joint_step=dataset.max_joint_step,
        )

    @property
    def task_parameter_names(self) -> list[str]:
        """The task parameters, in the order of the ``(M, m)`` arrays methods take."""
        return list(self.task_parameter_bounds)

    def to_dict(self) -> dict:
        """The JSON stored in a run's metadata; the motion limits only when the dataset declares them."""
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if not self.joint_limits:
            del data["joint_limits"]
        if self.max_joint_step is None:
            del data["max_joint_step"]
        return data

    @classmethod
    def from_dict(cls, data: object, where: str) -> DatasetSummary:
        """Read :meth:`to_dict` output (of the current run format, :func:`nfmp.runs.upgrade_meta`); a
        :class:`CheckpointError` at ``where`` names a missing, unknown or malformed entry."""
        if not isinstance(data, dict):
            raise CheckpointError(where, f"its dataset summary must be an object, got {type(data).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        optional = {"joint_limits", "max_joint_step"}
        unknown = sorted(set(data) - set(names))
        missing = sorted(set(names) - optional - set(data))
        if unknown or missing:
            raise CheckpointError(where, f"its dataset summary has unknown entries {unknown} and lacks {missing}")
        checks = {
            "task": _is_text(data["task"]),
            "scene_modality": _is_text(data["scene_modality"]),
            "joint_names": _is_text_list(data["joint_names"]),
            "units": _is_text(data["units"]),
            "scene_signature": isinstance(data["scene_signature"], list),
            "demo_names": _is_text_list(data["demo_names"]),
            "trajectory_steps": isinstance(data["trajectory_steps"], int) and not isinstance(data["trajectory_steps"], bool),
            "task_parameter_bounds": _is_bounds(data["task_parameter_bounds"]),
            "joint_limits": _is_bounds(data.get("joint_limits", {})),
            "max_joint_step": data.get("max_joint_step") is None or _is_number(data["max_joint_step"]),
        }
        wrong = [name for name, ok in checks.items() if not ok]
        if wrong:
            raise CheckpointError(where, f"its dataset summary has malformed entries: {', '.join(wrong)}")
        return cls(
            task=data["task"],
            scene_modality=data["scene_modality"],
            joint_names=list(data["joint_names"]),
            units=data["units"],
            scene_signature=list(data["scene_signature"]),
            demo_names=list(data["demo_names"]),
            trajectory_steps=data["trajectory_steps"],
            task_parameter_bounds={k: list(v) for k, v in data["task_parameter_bounds"].items()},
            joint_limits={k: list(v) for k, v in data.get("joint_limits", {}).items()},
            max_joint_step=data.get("max_joint_step"),
        )


def _is_text(value: object) -> bool:
    return isinstance(value, str)


def _is_text_list(value: object) -> bool:
    return isinstance(value, list) and all(isinstance(item, str) for item in value)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_bounds(value: object) -> bool:
    """``{name: [low, high]}`` with numbers."""
    return isinstance(value, dict) and all(
        isinstance(k, str) and isinstance(v, list) and len(v) == 2 and all(_is_number(x) for x in v) for k, v in value.items()
    )
