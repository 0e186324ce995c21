"""``python -m tissuerl.hardware.fake``: run the fake Raven node (see ``--help``)."""

from __future__ import annotations

from tissuerl.hardware.fake.node import main

if __name__ == "__main__":
    main()
