"""``python -m flows.cli`` is ``da2``."""

import sys

from flows.cli import main

sys.exit(main())
