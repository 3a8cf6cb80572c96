"""``python -m robocrane.apps.panel``: the panel process (:func:`robocrane.apps.panel.app.main`).

It ends when :func:`main` returns, whatever threads the web server may leave behind:
a panel must never outlive its controller serving its port."""

import os
import sys

from robocrane.apps.panel.app import main

code = main()
sys.stdout.flush()
sys.stderr.flush()
os._exit(code)
