"""``python -m benchmarks``: the reproduction report (see :mod:`benchmarks.report`)."""
from benchmarks.report import main

raise SystemExit(main())
