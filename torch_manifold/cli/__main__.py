"""``python -m torch_manifold.cli`` runs the ``torch-manifold`` command (as ``python -m torch_manifold``)."""
import sys

from . import main

sys.exit(main())
