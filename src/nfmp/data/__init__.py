"""Demonstrations, the on-disk dataset format, validation, time resampling and the dataset summary a fitted
model keeps."""

from nfmp.data.demonstration import (
    Demonstration,
    DemonstrationSet,
    Trajectory,
    normalise_times,
    resample_trajectory,
)
from nfmp.data.folder import (
    DatasetWriter,
    check_dataset_folder,
    load_dataset,
    publish_folder,
    read_scene_file,
    read_trajectory_file,
    staging_folder,
    write_dataset,
)
from nfmp.data.summary import DatasetSummary

__all__ = [
    "check_dataset_folder",
    "DatasetSummary",
    "DatasetWriter",
    "Demonstration",
    "DemonstrationSet",
    "Trajectory",
    "load_dataset",
    "normalise_times",
    "publish_folder",
    "read_scene_file",
    "read_trajectory_file",
    "resample_trajectory",
    "staging_folder",
    "write_dataset",
]
