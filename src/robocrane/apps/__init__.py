"""The applications built on the library and the control core: the ``simulate``
harness, scripted scenarios, the friction identification, the demo, the benchmark
suite and the ``robocrane`` command line (:mod:`robocrane.apps.cli`).

Nothing in :mod:`robocrane.control` imports from here: the controller runs the same
whether a scenario, the servo command or a user's script drives it.
"""
