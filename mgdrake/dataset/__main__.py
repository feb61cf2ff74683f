"""``python -m mgdrake.dataset {stats,verify} DIR``: runs ``mgdrake.dataset.cli.main``."""

import sys

from mgdrake.dataset.cli import main

sys.exit(main())
