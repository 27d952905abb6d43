"""Demonstrations, the on-disk dataset format, validation and time resampling."""

from nfmp.data.demonstration import (
    Demonstration,
    DemonstrationSet,
    Trajectory,
    normalise_times,
    resample_trajectory,
)
from nfmp.data.folder import check_dataset_folder, load_dataset, read_scene_file, read_trajectory_file, write_dataset

__all__ = [
    "check_dataset_folder",
    "Demonstration",
    "DemonstrationSet",
    "Trajectory",
    "load_dataset",
    "normalise_times",
    "read_scene_file",
    "read_trajectory_file",
    "resample_trajectory",
    "write_dataset",
]
