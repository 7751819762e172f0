"""``python -m ad_arch.cli ARGS`` is ``ad ARGS`` (tests run it with their own interpreter)."""

import sys

from .program import main

sys.exit(main())
