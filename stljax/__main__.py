"""``python -m stljax``: the ``stljax`` command (`stljax.cli`)."""

import sys

from stljax.cli import main

sys.exit(main())
