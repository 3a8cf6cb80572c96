"""``python -m robocrane.apps.panel``: the panel process (:func:`robocrane.apps.panel.app.main`)."""

import sys

from robocrane.apps.panel.app import main

sys.exit(main())
