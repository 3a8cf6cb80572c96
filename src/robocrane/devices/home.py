"""``robocrane home``: make the winch drives' position reference and write it.

:func:`make_home_reference` opens the profile's CAN bus and drives (without a
reference), then, by the profile's ``[reference] method``:

* ``"at-home"``: takes the drives' positions as the model's home pose (the
  caller confirms the crane stands there: ``--at-home``);
* ``"homing"``: runs every drive's CiA 402 homing method (0x6098) with the
  profile's speeds and acceleration (in m/s of cable, scaled here to drive
  units), the mark being position 0 (0x607C) at ``homing_lengths_m``;

and writes the reference file atomically (:mod:`robocrane.devices.reference`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from robocrane.errors import RobocraneError
from robocrane.hwprofile import HardwareProfile, HardwareProfileError

if TYPE_CHECKING:
    from robocrane.crane import Crane
    from robocrane.devices.reference import ReferenceRecord

__all__ = ["make_home_reference"]


def make_home_reference(profile: HardwareProfile, crane: Crane, *, at_home: bool = False,
                        network: Any = None,
                        progress: Callable[[str], None] | None = None
                        ) -> tuple[ReferenceRecord, str]:
    """Reference the drives as the profile says and write the file; ``(record, path)``.

    Args:
        profile: a profile with canopen drives (and its ``[reference]``).
        crane: the crane model (encoder scaling, the home pose).
        at_home: the operator confirms the platform stands at the home pose
            (required by ``method = "at-home"``).
        network: a connected :class:`canopen.Network` instead of the profile's bus.
        progress: called with a line of text now and then.

    Raises:
        HardwareProfileError: not canopen drives, or ``at-home`` without ``at_home``.
        CanopenError: the bus, a drive, or the homing failed.
    """
    from robocrane.devices.canopen402 import CanopenDrives, open_network
    from robocrane.devices.open import cia402_config
    from robocrane.devices.reference import make_reference, save_reference

    co, ref = profile.drives.canopen, profile.reference
    if co is None or ref is None:
        raise HardwareProfileError(profile.source, "drives.backend",
                                   "a position reference is for canopen drives")
    if ref.method == "at-home" and not at_home:
        raise HardwareProfileError(profile.source, "reference.method",
                                   "\"at-home\" takes the drives' positions as the model's "
                                   "home pose: put the platform there, then confirm with "
                                   "--at-home")
    if crane.encoders is None:
        raise RobocraneError(f"model {crane.name!r} has no [encoders]")
    say = progress or (lambda text: None)
    own = network is None
    net = open_network(co.interface, co.channel, co.bitrate) if own else network
    drives = CanopenDrives(net, co.node_ids, cia402_config(profile, crane))
    try:
        drives.start()
        if ref.method == "homing":
            cpm = np.abs(np.asarray(crane.encoders.counts_per_m, dtype=np.float64))
            upc = np.asarray(co.units_per_count, dtype=np.float64)
            k = cpm * upc
            speeds = [(ref.homing_speeds_m_s[0] * k[i], ref.homing_speeds_m_s[1] * k[i])
                      for i in range(6)]
            positions = drives.home(ref.homing_method, speeds,
                                    list(ref.homing_accel_m_s2 * k), 0, ref.homing_timeout_s,
                                    progress=say)
            record = make_reference(profile, crane, positions, homed=True)
        else:
            record = make_reference(profile, crane, drives.positions_drive_units())
        save_reference(ref.file, record)
        return record, ref.file
    finally:
        drives.close()
        if own:
            net.disconnect()
