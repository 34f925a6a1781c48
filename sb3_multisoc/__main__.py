"""``python -m sb3_multisoc``: the ``sb3-multisoc`` command line."""

import sys

from .run.cli import main

sys.exit(main())
