"""Opening a CAN bus for the CANopen devices: :func:`open_network`.

python-can interfaces by name: ``socketcan`` (a real ``can0``, or ``vcan0``
where the kernel has the vcan module), ``virtual`` (one process, tests), and
``udp_multicast``, which needs no kernel module and crosses processes: its
channel is ``GROUP:PORT`` (:func:`split_udp_channel`), sent with TTL 0 so the
frames never leave this machine.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Final

from robocrane.errors import RobocraneError

if TYPE_CHECKING:
    import canopen

__all__ = ["NOTIFIER_CYCLE_S", "open_network", "split_udp_channel"]

NOTIFIER_CYCLE_S: Final = 0.1
"""Receive-thread poll timeout (python-canopen's default 1 s makes closing slow)."""


def split_udp_channel(channel: str) -> tuple[str, int | None]:
    """A udp_multicast channel ``GROUP`` or ``GROUP:PORT`` (IPv6: ``[GROUP]:PORT``).

    python-can's udp_multicast sockets bind the port on every address, so two
    groups on one port hear each other: the port, not the group, keeps runs apart.

    Raises:
        CanopenError: a port that is not 1..65535.
    """
    from robocrane.devices.canopen402 import CanopenError

    text = channel.strip()
    group, port = text, None
    if text.startswith("["):
        host, _, rest = text[1:].partition("]")
        group, port = host, rest[1:] if rest.startswith(":") else None
    elif text.count(":") == 1:
        group, port = text.split(":")
    if port is None:
        return group, None
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise CanopenError(0, f"udp_multicast channel {channel!r}: the port must be 1..65535")
    return group, int(port)


def open_network(interface: str, channel: str, bitrate: int | None = None,
                 **kwargs: Any) -> canopen.Network:
    """A connected :class:`canopen.Network` on a new python-can bus.

    Args:
        interface: python-can interface (``"socketcan"``, ``"virtual"``,
            ``"udp_multicast"``, ...).
        channel: its channel (``"can0"``, any name for ``virtual``, ``GROUP:PORT``
            for ``udp_multicast``, whose frames stay on this machine: TTL 0).
        bitrate: bit rate [bit/s]; not passed for ``virtual`` or when None.
        **kwargs: further python-can bus arguments.

    Raises:
        CanopenError: the interface cannot be opened (the message says which).
        RobocraneError: python-can or canopen is not installed.
    """
    from robocrane.devices.canopen402 import CanopenError

    try:
        import can
        import canopen
    except ImportError as exc:
        raise RobocraneError(f"CANopen support needs python-can and canopen ({exc}): "
                             "pip install 'robocrane[canopen]'") from None

    args: dict[str, Any] = dict(kwargs)
    if bitrate is not None and interface not in ("virtual", "udp_multicast"):
        args["bitrate"] = int(bitrate)
    if interface == "udp_multicast":
        channel, port = split_udp_channel(channel)
        if port is not None:
            args.setdefault("port", port)
        # TTL 0: the frames never leave this machine (set hop_limit to span a LAN)
        args.setdefault("hop_limit", 0)
    try:
        bus = can.Bus(interface=interface, channel=channel, **args)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise CanopenError(0, f"cannot open CAN interface {interface!r} channel {channel!r}: "
                           f"{exc}") from exc
    network = canopen.Network(bus)
    network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
    network.connect()
    return network
