"""Where example-robot-data's URDFs are (not a test module).

example-robot-data is part of the development install (``[dev]``, scripts/install.sh), so a test that needs it
fails when it is missing: a broken install, not a reason to skip. ``TM_SKIP_ERD=1`` skips those tests on
purpose (an install without the extra), as ``TM_SKIP_THESEUS=1`` does for theseus.
"""
from __future__ import annotations

import importlib.util
import os
import site
import sys
import sysconfig
from pathlib import Path

import pytest

MISSING = ("example-robot-data is not installed, but it is part of the development install "
           "(pip install example-robot-data, or scripts/install.sh); set TM_SKIP_ERD=1 to skip its tests on purpose")


def find() -> Path | None:
    """``.../share/example-robot-data/robots`` of the installed example-robot-data (cmeel prefix), if any."""
    bases = [*site.getsitepackages(), sysconfig.get_paths()["purelib"], *sys.path]
    spec = importlib.util.find_spec("cmeel")
    if spec is not None and spec.origin:
        bases.append(str(Path(spec.origin).parents[1]))
    for base in bases:
        path = Path(base) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if path.is_dir():
            return path
    return None


ROOT = find()
SKIPPED = os.environ.get("TM_SKIP_ERD", "0") == "1"


def robots_dir() -> Path:
    """The robots folder; fails the calling test when it is missing (skips it with ``TM_SKIP_ERD=1``)."""
    if ROOT is None:
        if SKIPPED:
            pytest.skip("TM_SKIP_ERD=1: example-robot-data was left out on purpose")
        pytest.fail(MISSING)
    return ROOT
