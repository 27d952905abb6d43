"""The options of the field building blocks: a coordinate MLP's size and a hypernetwork's form."""

from __future__ import annotations

from dataclasses import dataclass

HYPER_FORMS = ("fused", "per-tensor")
"""``fused``: one trunk MLP and one linear output layer produce every target tensor; ``per-tensor``: one small MLP
per generated tensor (the authors' code)."""


@dataclass(frozen=True)
class FieldConfig:
    """A coordinate MLP on a Fourier encoding: ``hidden_layers`` ReLU layers of ``hidden_width``, ``bands`` bands."""

    hidden_width: int
    hidden_layers: int
    bands: int

    def problems(self, where: str) -> list[str]:
        """What is wrong with these values, in words (empty when nothing is)."""
        if self.hidden_width >= 1 and self.hidden_layers >= 1 and self.bands >= 0:
            return []
        return [f"{where}: hidden_width and hidden_layers must be >= 1 and bands >= 0, got {self}"]


@dataclass(frozen=True)
class HyperConfig:
    """A hypernetwork: ``form`` is one of :data:`HYPER_FORMS`, its MLP ``hidden_layers`` x ``hidden_width``."""

    form: str = "fused"
    hidden_width: int = 64
    hidden_layers: int = 2

    def problems(self, where: str) -> list[str]:
        """What is wrong with these values, in words (empty when nothing is)."""
        if self.form in HYPER_FORMS:
            return []
        return [f"{where}.form must be one of {HYPER_FORMS}, got {self.form!r}"]
