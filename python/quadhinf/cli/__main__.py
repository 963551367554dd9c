"""``python -m quadhinf.cli``: the same as the ``quadhinf`` command."""

import sys

from quadhinf.cli import main

sys.exit(main())
