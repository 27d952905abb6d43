"""What every importer shares: the optional libraries and the extra that installs each, episode selections, time
stamps and units made into an nfmp trajectory, images made into an ``rgb`` scene, and the streaming write of the
output folder (whole or not at all, with a progress bar)."""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import ModuleType

import numpy as np
from tqdm import tqdm

from nfmp.data import DatasetWriter, Demonstration, DemonstrationSet
from nfmp.errors import DatasetError, NfmpError

UNITS = ("rad", "deg", "m")
"""What the source's joint values are in (``--units``); degrees are converted to radians."""


class MissingExtraError(NfmpError):
    """A format's library is not installed; the message names the extra that installs it."""


def require(module: str, extra: str) -> ModuleType:
    """Import ``module`` (a format's library, e.g. ``pyarrow.parquet``) or raise :class:`MissingExtraError` naming
    the ``extra`` of nfmp that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingExtraError(f"this needs {module.split('.')[0]} ({err}); install it with: pip install 'nfmp[{extra}]'") from None


def not_found(where: str | os.PathLike, kind: str, wanted: str, available: Iterable[str]) -> DatasetError:
    """The error for a key, feature or topic that is not there, listing the ones that are."""
    names = sorted(str(name) for name in available)
    return DatasetError(where, f"has no {kind} {wanted!r}; available: {', '.join(names) if names else 'none'}")


def select(text: str | None, count: int, where: str) -> list[int]:
    """The positions ``--episodes`` picks out of ``count``: ``None`` (all), ``N``, ``A:B`` (Python slice, either
    end optional) or a comma list of those."""
    if text is None:
        return list(range(count))
    picked: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            bounds = [int(v) if v.strip() else None for v in part.split(":", 1)]
        except ValueError:
            raise NfmpError(f"--episodes {text!r}: expected N, A:B or a comma list of them") from None
        if len(bounds) == 2:
            picked.extend(range(count)[slice(*bounds)])
        elif bounds[0] is None or not 0 <= bounds[0] < count:
            raise DatasetError(where, f"has {count} episodes; --episodes {part!r} is not one of them")
        else:
            picked.append(bounds[0])
    if not picked:
        raise DatasetError(where, f"--episodes {text!r} selects none of its {count} episodes")
    return sorted(set(picked))


def check_stamps(stamps: np.ndarray, where: str) -> np.ndarray:
    """Time stamps ``(T,)`` (any unit) that must be finite and strictly increasing, as float64; a duplicate or a
    step back is refused naming its row."""
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if len(stamps) < 2:
        raise DatasetError(where, f"needs at least 2 time steps, got {len(stamps)}")
    if not np.isfinite(stamps).all():
        raise DatasetError(where, f"has NaN or infinite time stamps (row {int(np.flatnonzero(~np.isfinite(stamps))[0])})")
    steps = np.diff(stamps)
    if np.any(steps <= 0):
        row = int(np.flatnonzero(steps <= 0)[0]) + 1
        what = "a duplicated" if steps[row - 1] == 0 else "a decreasing (out of order)"
        raise DatasetError(where, f"has {what} time stamp at row {row}: {stamps[row - 1]:.9g} then {stamps[row]:.9g}")
    return stamps


def joint_values(values: np.ndarray, units: str, where: str) -> np.ndarray:
    """``(T, n)`` joint values of a source in ``units`` as float64, degrees turned into radians; NaNs refused."""
    if units not in UNITS:
        raise NfmpError(f"--units must be one of {', '.join(UNITS)}, got {units!r}")
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2:
        raise DatasetError(where, f"the joint values must be (T, n), got shape {values.shape}")
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        raise DatasetError(where, f"has NaN or infinite joint values in row(s) {bad[:5].tolist()}")
    return np.radians(values) if units == "deg" else values


def stored_units(units: str) -> str:
    """The dataset's ``units`` for a source in ``units`` (degrees are stored as radians)."""
    return "rad" if units == "deg" else units


def joint_names(given: str | None, source: Sequence[str] | None, count: int, where: str) -> list[str]:
    """The joint names: ``--joint-names a,b,...`` if given, else the source's if there is one per column, else
    ``joint_0 .. joint_{count-1}``."""
    if given is not None:
        names = [n.strip() for n in given.split(",") if n.strip()]
        if len(names) != count:
            raise DatasetError(where, f"has {count} joint values per row, but --joint-names gives {len(names)} names")
        return names
    if source is not None and len(source) == count and len(set(source)) == count and all(isinstance(n, str) and n for n in source):
        return list(source)
    return [f"joint_{k}" for k in range(count)]


def rgb_image(image: np.ndarray, where: str) -> np.ndarray:
    """A camera image as an ``rgb`` scene ``(H, W, 3)`` uint8: from ``(H, W, 3)``, ``(3, H, W)``, ``(H, W)`` or
    ``(H, W, 4)``, uint8 or floats in [0, 1]."""
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[0] in (1, 3) and image.shape[2] not in (1, 3, 4):
        image = np.moveaxis(image, 0, -1)
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3 or image.shape[2] not in (1, 3, 4):
        raise DatasetError(where, f"is not an image: shape {image.shape} (expected (H, W, 3))")
    if image.dtype.kind == "f":
        image = np.clip(np.round(image * 255.0), 0, 255)
    elif image.dtype != np.uint8:
        raise DatasetError(where, f"has {image.dtype} pixels; expected uint8 or floats in [0, 1]")
    image = image.astype(np.uint8)
    if image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    return np.ascontiguousarray(image[:, :, :3])


def write_demos(
    header: DemonstrationSet,
    demos: Iterable[Demonstration],
    out: str | os.PathLike,
    total: int,
    overwrite: bool = False,
    progress: bool = True,
    attach: Callable[[Demonstration, Path], None] | None = None,
) -> Path:
    """Write ``demos`` (made one at a time, so that only one scene is in memory) as the dataset ``out`` with
    ``header``'s metadata; a progress bar over ``total`` demos; ``attach(demo, folder)`` may add files to each
    demo's folder. Written whole or not at all (:class:`nfmp.data.DatasetWriter`); returns the manifest path."""
    with DatasetWriter(header, out, overwrite=overwrite) as writer:
        for demo in tqdm(demos, total=total, desc=f"importing into {Path(out).name}", unit="demo", disable=not progress):
            folder = writer.add(demo)
            if attach is not None:
                attach(demo, folder)
        return writer.finish()


def resample(stamps: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values (T, n)`` sampled at increasing ``stamps (T,)`` onto ``at (K,)``:
    ``(K, n)``."""
    return np.stack([np.interp(at, stamps, values[:, j]) for j in range(values.shape[1])], axis=1)
