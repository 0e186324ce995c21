"""``python -m tissuerl.demos``: the ``tissuerl-demo`` command (:mod:`tissuerl.demos.cli`)."""

from __future__ import annotations

import sys

from tissuerl.demos.cli import main

if __name__ == "__main__":
    sys.exit(main())
