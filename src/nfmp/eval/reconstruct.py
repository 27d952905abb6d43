"""What a trained NFMP run's scene field draws: every training scene at its learned embedding, and the scenes along
the straight line between two training embeddings (the paper's interpolation figure), written as observation
files (images, meshes) with pictures where the modality has them (``nfmp reconstruct``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm.auto import tqdm

from nfmp.data import DemonstrationSet
from nfmp.errors import ConfigError, DatasetError
from nfmp.eval.figures import image_grid, save_png
from nfmp.predict import TrainedRun, render_scenes


@dataclass
class Reconstruction:
    """What :func:`reconstruct` wrote.

    Attributes:
        scenes: the training scenes' files, in training order.
        interpolation: the ``interpolation_<k>`` files, from the first scene of the pair to the second.
        pictures: ``training.png`` and ``interpolation.png`` where the modality has previews (else empty).
        between: the names of the two interpolated training scenes.
    """

    scenes: list[Path]
    interpolation: list[Path]
    pictures: list[Path]
    between: tuple[str, str]


def reconstruct(
    run: TrainedRun,
    out: Path,
    training_set: DemonstrationSet | None = None,
    between: tuple[int, int] | None = None,
    frames: int = 7,
    progress: bool = False,
) -> Reconstruction:
    """Write the run's training scenes and ``frames`` scenes between the training scenes ``between`` (default:
    the first and the last) into ``out``; ``training_set`` (the run's training dataset) adds the observed scenes
    above the reconstructions in ``training.png``; ``progress``: a progress bar over the scenes rendered (a
    surface scene's marching cubes take seconds each)."""
    codes, names, modality = run.model.embeddings.detach(), run.dataset.demo_names, run.modality
    first, last = between or (0, len(names) - 1)
    for index in (first, last):
        if not 0 <= index < len(names):
            raise ConfigError(f"--between index {index} is outside 0..{len(names) - 1}")
    if frames < 2:
        raise ConfigError("--frames must be at least 2")
    truth = None
    if training_set is not None:
        if [d.name for d in training_set.demos] != names:
            raise DatasetError("training dataset", "its demos are not the ones this run was trained on")
        truth = training_set.scene_list()
    mix = torch.linspace(0.0, 1.0, frames).unsqueeze(1)
    wanted = torch.cat([codes, (1 - mix) * codes[first] + mix * codes[last]])
    rendered = [render_scenes(run, code[None])[0] for code in tqdm(wanted, desc="reconstruct", unit="scene", disable=not progress)]
    renders, strip = rendered[: len(codes)], rendered[len(codes) :]
    out.mkdir(parents=True, exist_ok=True)
    scenes = [modality.save_export(render, out / name) for name, render in zip(names, renders)]
    interpolation = [modality.save_export(render, out / f"interpolation_{k}") for k, render in enumerate(strip)]
    rows = [renders] if truth is None else [truth, renders]
    previews = [[modality.preview(o) for o in row] for row in [*rows, strip]]
    pictures = []
    if all(p is not None for row in previews for p in row):
        pictures = [save_png(image_grid(previews[:-1]), out / "training.png", scale=2), save_png(image_grid(previews[-1:]), out / "interpolation.png", scale=2)]
    return Reconstruction(scenes, interpolation, pictures, (names[first], names[last]))
