"""Package list for setuptools; all other metadata is in pyproject.toml.

``packages.find`` cannot discover ``torch_manifold.robot_files`` (its files live in the top-level
``robots/`` folder, mapped by ``package-dir``), so the list is found here and that package added.
"""
from setuptools import find_packages, setup

setup(packages=find_packages(include=["torch_manifold", "torch_manifold.*"]) + ["torch_manifold.robot_files"])
