"""What the sub-commands of the ``torch-manifold`` command share: the program's name, the user error and its exit
status, the parser whose errors are one line, and the checks of common arguments."""
from __future__ import annotations

import argparse
import importlib
import tempfile
from pathlib import Path
from typing import NoReturn

from ..errors import ManifoldError

PROG = "torch-manifold"
#: exit status of a user error (argparse's own status for a bad command line)
USAGE_ERROR = 2


class CommandError(ManifoldError):
    """A user error of the command: :func:`~torch_manifold.cli.main` prints its message on one line and exits with
    status 2."""


class Parser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line, ``torch-manifold: error: ...``, instead of a usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(USAGE_ERROR, f"{PROG}: error: {message} (see '{self.prog} --help')\n")


def prepare_out(out: str | Path) -> Path:
    """``out`` as a writable folder, created if missing; a :class:`CommandError` naming the problem otherwise."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise CommandError(f"--out {path} is an existing file, not a folder (the figures go into a folder)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise CommandError(f"cannot write to --out {path}: {exc.strerror or exc}") from None
    return path


def check_seed(seed: int) -> int:
    """``seed`` if it is an integer in ``[0, 2**63)``, else a :class:`CommandError`."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise CommandError(f"--seed must be an integer in [0, 2**63), got {seed!r}")
    return seed


def require(*modules: str, extra: str) -> None:
    """A :class:`CommandError` that names the pip extra when one of the optional ``modules`` is missing."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            raise CommandError(f"this command needs {name}: pip install 'torch-manifold[{extra}]'") from None
