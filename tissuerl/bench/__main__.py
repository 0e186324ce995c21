"""``python -m tissuerl.bench``: the ``tissuerl-bench`` command (:mod:`tissuerl.bench.cli`)."""

import sys

from tissuerl.bench.cli import main

sys.exit(main())
