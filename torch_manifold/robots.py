"""Robots shipped with the package, loaded by name: ``torch_manifold.robots.load("panda")``."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

_FILES = {
    "panda": "panda.urdf",
    "planar3": "planar3.urdf",
}


def available() -> list[str]:
    """Names accepted by :func:`urdf_path` and :func:`load`."""
    return sorted(_FILES)


def urdf_path(name: str) -> Path:
    """Filesystem path of a shipped robot's URDF (works after a non-editable install)."""
    if name not in _FILES:
        raise ValueError(f"unknown robot {name!r}; available: {available()}")
    path = Path(str(resources.files("torch_manifold.robot_files").joinpath(_FILES[name])))
    if not path.is_file():
        raise FileNotFoundError(f"robot file {path} is missing from the installation")
    return path
