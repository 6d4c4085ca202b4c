"""``python -m torch_manifold`` runs the ``torch-manifold`` command (see :mod:`torch_manifold.cli`)."""
import sys

from .cli import main

sys.exit(main())
