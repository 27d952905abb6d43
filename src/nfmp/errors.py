"""Exceptions with messages that name the file (or object) at fault and what is wrong with it."""

from __future__ import annotations


class NfmpError(Exception):
    """Base class for every error nfmp raises on bad input."""


class LocatedError(NfmpError, ValueError):
    """An error about one file or object: ``str(err)`` is ``"<where>: <problem>"``."""

    def __init__(self, where: str, problem: str) -> None:
        self.where = str(where)
        self.problem = problem
        super().__init__(f"{self.where}: {problem}")

    def __reduce__(self):
        """Pickle by ``(where, problem)``, so that the error crosses into the process that started a worker or a Ray
        task."""
        return type(self), (self.where, self.problem)


class DatasetError(LocatedError):
    """A dataset folder, manifest, scene or trajectory is missing or malformed."""


class CheckpointError(LocatedError):
    """A run folder or checkpoint is missing, corrupt, truncated or not an nfmp checkpoint."""


class ConfigError(NfmpError, ValueError):
    """An unknown preset, option or an invalid configuration value."""


class UnsafeOutputError(NfmpError):
    """A result that must not reach a robot, e.g. a trajectory with NaN or infinite values; nothing is written."""


class OutOfDistributionError(UnsafeOutputError):
    """``--strict`` and a scene the run flags as unlike its training scenes (:mod:`nfmp.ood`); nothing is written.
    The command line exits with :data:`OUT_OF_DISTRIBUTION_EXIT` instead of the usual 2."""


OUT_OF_DISTRIBUTION_EXIT = 3
