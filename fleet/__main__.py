"""``python -m fleet``: the same as the ``fleet`` command."""

import sys

from .cli import main

sys.exit(main())
