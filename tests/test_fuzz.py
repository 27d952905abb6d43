"""Property-based fuzzing of the dataset files: whatever a manifest, CSV or NPY file holds, loading either works or
raises one of nfmp's own errors (naming the file), never anything else."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nfmp.data import load_dataset, write_dataset
from nfmp.data.synthetic import grid_dataset
from nfmp.errors import NfmpError

FUZZ = settings(max_examples=200, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
TEMPLATE = grid_dataset(2, size=8, steps=5)

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10, 10) | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12,
)
MANIFEST_KEYS = ["format", "version", "task", "scene_modality", "joint_names", "units", "task_parameter_bounds",
                 "metadata", "joint_limits", "max_joint_step", "demos"]
DEMO_KEYS = ["name", "scene", "trajectory", "trajectories", "task_parameters"]


def _loads_or_refuses(root: Path) -> None:
    try:
        load_dataset(root)
    except NfmpError as err:
        assert str(err)  # a message, naming where
    # any other exception fails the test


def _written(folder: str) -> Path:
    root = Path(folder) / "d"
    write_dataset(TEMPLATE, root)
    return root


@FUZZ
@given(
    replaced=st.dictionaries(st.sampled_from(MANIFEST_KEYS), json_values, max_size=3),
    removed=st.lists(st.sampled_from(MANIFEST_KEYS), max_size=2),
    demo_changes=st.dictionaries(st.sampled_from(DEMO_KEYS), json_values, max_size=3),
)
def test_any_manifest(replaced, removed, demo_changes):
    with tempfile.TemporaryDirectory() as folder:
        root = _written(folder)
        manifest = json.loads((root / "manifest.json").read_text())
        manifest.update(replaced)
        for key in removed:
            manifest.pop(key, None)
        if isinstance(manifest.get("demos"), list) and manifest["demos"] and isinstance(manifest["demos"][0], dict):
            manifest["demos"][0].update(demo_changes)
        (root / "manifest.json").write_text(json.dumps(manifest))
        _loads_or_refuses(root)


csv_cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=5), st.sampled_from(["", "t", "time", "joint_1"]))


@FUZZ
@given(
    header=st.lists(st.sampled_from(["t", "time", "joint_1", "joint_2", "joint_3", "x", "", "\ufeffjoint_1"]), max_size=5),
    rows=st.lists(st.lists(csv_cells, max_size=5), max_size=6),
    bom=st.booleans(),
    raw=st.binary(max_size=40),
)
def test_any_trajectory_csv(header, rows, bom, raw):
    with tempfile.TemporaryDirectory() as folder:
        root = _written(folder)
        text = ("\ufeff" if bom else "") + "\n".join(",".join(row) for row in [header, *rows])
        (root / "demo_000" / "trajectory.csv").write_text(text)
        _loads_or_refuses(root)
        (root / "demo_000" / "trajectory.csv").write_bytes(raw)
        _loads_or_refuses(root)


@FUZZ
@given(
    dtype=st.sampled_from(["float64", "float32", "int16", "uint8", "bool", "complex64", "U3", "object"]),
    shape=st.lists(st.integers(0, 6), max_size=3),
    fill=st.floats(allow_nan=True, allow_infinity=True, width=32),
    truncate=st.integers(0, 200),
)
def test_any_trajectory_npy(dtype, shape, fill, truncate):
    with tempfile.TemporaryDirectory() as folder:
        root = _written(folder)
        manifest = json.loads((root / "manifest.json").read_text())
        manifest["demos"][0]["trajectory"] = "demo_000/trajectory.npy"
        (root / "manifest.json").write_text(json.dumps(manifest))
        path = root / "demo_000" / "trajectory.npy"
        with np.errstate(invalid="ignore"):  # NaN cast to an integer dtype is part of the fuzz
            array = np.full(shape, fill if dtype not in ("U3", "object") else "a").astype(dtype)
        np.save(path, array, allow_pickle=True)  # an object array is pickled: the loader must refuse it unread
        if truncate:
            path.write_bytes(path.read_bytes()[: truncate])
        _loads_or_refuses(root)
