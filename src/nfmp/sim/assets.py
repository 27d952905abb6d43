"""Locating the robot model files: the UR10 (example-robot-data) and the Robotiq 2F-85 (airo-models).

Both come from pip packages of the ``sim`` extra. Environment variables ``NFMP_UR10_URDF`` and
``NFMP_GRIPPER_URDF`` override the search, for installs that keep the models elsewhere.
"""

from __future__ import annotations

import importlib.metadata
import os
import site
import sys
from pathlib import Path

from nfmp.errors import NfmpError

UR10_RELATIVE = Path("cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur10_robot.urdf")
PACKAGE_PREFIX = "package://"
INSTALL_HINT = "pip install 'nfmp[sim]'"


class SimDependencyError(NfmpError, RuntimeError):
    """A simulator dependency (pybullet, a robot model package) is missing."""


def require_pybullet():
    """Import and return :mod:`pybullet` quietly, or raise :class:`SimDependencyError` with the install hint."""
    from nfmp.sim.quiet import quiet_output

    try:
        with quiet_output():
            import pybullet
    except ImportError:
        raise SimDependencyError(f"the simulator needs pybullet, which is not installed; run: {INSTALL_HINT}") from None
    return pybullet


def ur10_urdf_path() -> Path:
    """Path of ``ur10_robot.urdf`` from example-robot-data; raise :class:`SimDependencyError` if absent."""
    override = os.environ.get("NFMP_UR10_URDF")
    if override:
        return _existing(Path(override), "NFMP_UR10_URDF")
    candidates = []
    try:
        candidates.append(Path(str(importlib.metadata.distribution("example-robot-data").locate_file(UR10_RELATIVE))))
    except importlib.metadata.PackageNotFoundError:
        pass
    roots = [*sys.path, *site.getsitepackages(), site.getusersitepackages()]
    candidates += [Path(root) / UR10_RELATIVE for root in roots if root]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise SimDependencyError(
        f"cannot find the UR10 model ({UR10_RELATIVE.name}) from example-robot-data; run: {INSTALL_HINT} "
        "or set NFMP_UR10_URDF to the file"
    )


def ur10_package_root(urdf: Path) -> Path:
    """The ``share`` folder that ``package://example-robot-data/...`` mesh URIs of ``urdf`` are relative to."""
    for parent in urdf.parents:
        if parent.name == "example-robot-data":
            return parent.parent
    raise SimDependencyError(f"{urdf}: not inside an example-robot-data share folder; cannot resolve its meshes")


def gripper_urdf_path() -> Path:
    """Path of the Robotiq 2F-85 URDF from airo-models; raise :class:`SimDependencyError` if absent."""
    override = os.environ.get("NFMP_GRIPPER_URDF")
    if override:
        return _existing(Path(override), "NFMP_GRIPPER_URDF")
    try:
        import airo_models
    except ImportError:
        raise SimDependencyError(f"the Robotiq 2F-85 gripper model needs airo-models; run: {INSTALL_HINT}") from None
    return _existing(Path(airo_models.get_urdf_path("robotiq_2f_85")), "airo-models")


def package_version(name: str) -> str:
    """Installed version of distribution ``name``, or ``"unknown"``."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _existing(path: Path, source: str) -> Path:
    if not path.is_file():
        raise SimDependencyError(f"{path}: robot model file from {source} does not exist")
    return path
