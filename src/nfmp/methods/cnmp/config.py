"""The options of the CNMP baselines (:class:`CNMPConfig`) and their presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from nfmp.config import AUTO, MOTION_SPACES
from nfmp.errors import ConfigError
from nfmp.methods.cnmp.encoders import IMAGE_BACKBONES

SELECTIONS = ("final", "validation")
LR_DECAYS = ("cosine", "none")
IMAGE_NORMALISATIONS = ("mean-image", "none")


@dataclass(frozen=True)
class CNMPConfig:
    """Sizes and training budget of a CNMP baseline.

    Network: encoder ``encoder_layers`` linear layers of ``width`` (ReLU between, last linear); decoder
    ``[r, t] -> decoder_hidden_layers x width -> 2n`` (``[r, c, t]`` with ``condition_decoder``: the conditioning
    ``c`` in every target query as well, as the original CNMP's task-parameter experiment feeds it); std =
    softplus + ``min_std`` (standardised units). C-CNMP's image input is normalised by ``image_normalisation``
    (:func:`image_normalisation`) and encoded by the ``image_encoder`` backbone (:data:`IMAGE_BACKBONES`); TP-CNMP
    ignores both.

    Training: Adam at ``lr`` (the gradient norm clipped to ``grad_clip`` when it is above 0); each step draws
    ``demos_per_step`` training demos (with replacement), and for each 1..``max_observations`` observation
    points and ``targets_per_demo`` target points at distinct time indices of its ``trajectory_steps``-step
    trajectory; with ``observe_start`` the first observation is always the start configuration (t = 0), which is
    what prediction conditions on (the original CNMP and the NFMP paper's baselines sample every observation at
    random).

    Budget, by ``selection``:

    - ``final`` (the original CNMP's fixed budget): train on every demo for ``steps`` steps and keep the final
      weights; with ``lr_decay="cosine"`` the learning rate falls from ``lr`` to ``lr * final_lr_fraction`` along
      a half cosine, so the last weights sit at a converged point instead of wherever the last step of a
      constant-rate run happened to land.
    - ``validation``: one demo of every ``validation_every_nth`` (at least one, when there are two or more demos)
      is held out, and every ``validate_every`` steps the held-out demos are predicted from their start
      configuration. Training stops at ``steps`` or once ``patience`` validations in a row have not improved on
      the best (0: never early). With ``refit`` the method is then trained again from the same seed on **all**
      demos for the best number of steps and those final weights are kept; without it, the best weights of the
      split run are kept (and the held-out demos are never trained on). Constant learning rate only.

    Either way the error of the training demos (predicted from their start) is recorded every ``validate_every``
    steps in the training info's ``history``.

    ``motion_space`` as NFMP's ``model.motion_space`` (:data:`nfmp.config.MOTION_SPACES`): the network learns the
    recorded joint angles, or tool poses (turned back into joints by inverse kinematics); ``auto`` is ``tool``
    for a dataset with a robot description.
    """

    preset: str = "paper"
    width: int = 128
    encoder_layers: int = 5
    decoder_hidden_layers: int = 4
    min_std: float = 1e-2
    steps: int = 100_000
    lr: float = 1e-4
    demos_per_step: int = 16
    max_observations: int = 5
    targets_per_demo: int = 10
    observe_start: bool = True
    condition_decoder: bool = True
    selection: str = "final"
    lr_decay: str = "cosine"
    final_lr_fraction: float = 0.01
    validate_every: int = 1000
    validation_every_nth: int = 5
    patience: int = 20
    refit: bool = True
    grad_clip: float = 0.0
    image_normalisation: str = "mean-image"
    image_encoder: str = "dcgan"
    trajectory_steps: int = 100
    motion_space: str = AUTO

    def validate(self) -> None:
        checks = [
            (self.width >= 1 and self.encoder_layers >= 1 and self.decoder_hidden_layers >= 1, "layer sizes must be >= 1"),
            (self.min_std >= 0, "min_std must be >= 0"),
            (self.steps >= 1 and self.lr > 0, "steps must be >= 1 and lr > 0"),
            (self.demos_per_step >= 1, "demos_per_step must be >= 1"),
            (self.max_observations >= 1 and self.targets_per_demo >= 1, "max_observations and targets_per_demo must be >= 1"),
            (self.max_observations + self.targets_per_demo <= self.trajectory_steps, "max_observations + targets_per_demo must not exceed trajectory_steps"),
            (self.validate_every >= 1, "validate_every must be >= 1"),
            (self.validation_every_nth >= 2, "validation_every_nth must be >= 2"),
            (self.patience >= 0, "patience must be >= 0"),
            (self.grad_clip >= 0, "grad_clip must be >= 0"),
            (self.motion_space in MOTION_SPACES, f"motion_space must be one of {', '.join(MOTION_SPACES)}, got {self.motion_space!r}"),
            (self.selection in SELECTIONS, f"selection must be one of {', '.join(SELECTIONS)}, got {self.selection!r}"),
            (self.lr_decay in LR_DECAYS, f"lr_decay must be one of {', '.join(LR_DECAYS)}, got {self.lr_decay!r}"),
            (0 < self.final_lr_fraction <= 1, "final_lr_fraction must be in (0, 1]"),
            (
                self.image_encoder in IMAGE_BACKBONES,
                f"image_encoder must be one of {', '.join(IMAGE_BACKBONES)}, got {self.image_encoder!r}",
            ),
            (
                self.image_normalisation in IMAGE_NORMALISATIONS,
                f"image_normalisation must be one of {', '.join(IMAGE_NORMALISATIONS)}, got {self.image_normalisation!r}",
            ),
            (
                self.selection == "final" or self.lr_decay == "none",
                "selection 'validation' chooses a step count on a constant learning rate; set lr_decay='none'",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"CNMP config: {message}")


CNMP_PRESETS = {
    "demo": CNMPConfig(preset="demo", steps=20_000, lr=1e-3, demos_per_step=8, grad_clip=1.0),
    "paper": CNMPConfig(preset="paper", steps=200_000, demos_per_step=16),
}
"""``demo``: 20k batched steps at lr 1e-3 decaying to 1e-5, the gradient norm clipped to 1, final weights (a few
minutes on one CPU core; chosen from the learning curves in docs/baselines.md). ``paper``: the original CNMP's
learning rate 1e-4 for 200k steps of 16 demos (the original used 1-2M steps of batch size 1); not measured here.
Both have the original task-parameter experiment's depth (encoder 5 layers, decoder 4 hidden) and feed the
conditioning to the decoder too."""


def pinned_presets(presets: dict[str, CNMPConfig], pinned: dict[str, object]) -> dict[str, CNMPConfig]:
    """``presets`` with the ``pinned`` options of a named variant set."""
    return {name: dataclasses.replace(config, **pinned) for name, config in presets.items()}


CCNMP_PRESETS = {
    "demo": dataclasses.replace(CNMP_PRESETS["demo"], steps=10_000, image_encoder="spatial-softmax"),
    "paper": dataclasses.replace(CNMP_PRESETS["paper"], image_encoder="spatial-softmax"),
}
"""C-CNMP's presets: as :data:`CNMP_PRESETS` with the spatial-softmax scene encoder (on the simulated tasks far
better than the NFMP paper's CNN, which ``c-cnmp-dcgan`` keeps) and half the ``demo`` steps (a C-CNMP step costs
several TP-CNMP steps for the scene CNN on 128 px images; docs/baselines.md has its learning curve)."""
