"""The run-time command channel into a running controller, and the snapshot it publishes.

* :class:`~robocrane.apps.channel.host.HostLink` — the host loop's hook: applies the
  commands that arrive on a Unix socket between cycles, and publishes snapshots of the
  controller into shared memory at a bounded rate;
* :class:`~robocrane.apps.channel.client.ChannelClient` — a client (``robocrane ctl``,
  the panel process);
* :mod:`~robocrane.apps.channel.protocol` — the messages (JSON lines);
* :mod:`~robocrane.apps.channel.snapshot` — the shared-memory snapshot;
* :mod:`~robocrane.apps.channel.rundir` — the private runtime directory.
"""

from robocrane.apps.channel.client import ChannelClient
from robocrane.apps.channel.host import HostLink
from robocrane.apps.channel.protocol import ChannelError
from robocrane.apps.channel.rundir import default_socket_path, runtime_dir

__all__ = ["ChannelClient", "ChannelError", "HostLink", "default_socket_path", "runtime_dir"]
