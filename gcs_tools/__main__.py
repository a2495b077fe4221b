"""``python -m gcs_tools``: the ``heli-gcs`` command line."""

import sys

from .cli import main

sys.exit(main())
