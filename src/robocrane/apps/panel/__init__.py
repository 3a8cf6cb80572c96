"""The operator's front panel (a web page served by viser, in its own process).

* :mod:`~robocrane.apps.panel.app` — the page and its server (the panel process);
* :mod:`~robocrane.apps.panel.logic` — who holds control, lit buttons, the scopes'
  window, colours (no viser);
* :mod:`~robocrane.apps.panel.scene` — the 3-D view;
* :mod:`~robocrane.apps.panel.process` — starting it beside a host loop;
* :mod:`~robocrane.apps.panel.live` — the live demo (``robocrane demo --panel``).

The panel talks to the controller only through the run-time command channel
(:mod:`robocrane.apps.channel`).
"""
