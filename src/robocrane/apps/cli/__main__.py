"""``python -m robocrane.apps.cli``: the ``robocrane`` command line."""

import sys

from robocrane.apps.cli import main

sys.exit(main())
