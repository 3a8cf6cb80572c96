"""The position reference of the winch drives: counts ↔ cable lengths, kept in a file.

Incremental encoders count from wherever they were at power-on, so a drive's
position says nothing about a cable's length until it has been *referenced*. A
hardware profile's ``[reference]`` says how (``hw/README.md``):

* ``method = "at-home"``: the crane stands at the model's home pose (the seed's
  home: ``T = trans(0, 0, h)``); each drive's position there is the home
  pose's cable length (``robocrane home --hw PROFILE --at-home``);
* ``method = "homing"``: each drive runs its CiA 402 homing method (0x6098) to
  its reference mark (a limit or home switch, or the current position), where its
  position becomes the home offset (0x607C, 0 here) and its cable is
  ``homing_lengths_m`` long (``robocrane home --hw PROFILE``).

The reference is a small JSON file (:class:`ReferenceRecord`) that the profile
names, written atomically (a temporary file in the same directory, flushed, then
renamed over the old one, so a crash leaves the old file or the new one, never
half of either). While the drives run, the driver keeps the file's
``last_units`` (the last known drive positions) up to date; at start-up
:func:`check_reference` compares them with where the drives are: a drive that
moved while nobody watched, or lost its count in a power cycle, no longer has a
reference. Without a valid reference the drives refuse servo-on
(:attr:`~robocrane.devices.interfaces.DriveFault.NOT_REFERENCED`), with the
problem and the command that makes one.

Interface counts (what the controller reads, 0 at the home pose) follow from a
reference as ``c_i = p_i / u_i − o_i`` with the drive position ``p_i`` [drive
units], ``units_per_count`` ``u_i`` and the offset
``o_i = p_ref_i / u_i − k_i·(L_ref_i − L_home_i)`` (``k_i`` the model's signed
``counts_per_m``).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from robocrane.errors import RobocraneError

if TYPE_CHECKING:
    from robocrane.crane import Crane
    from robocrane.devices.canopen402 import DriveReference
    from robocrane.hwprofile import HardwareProfile

__all__ = [
    "FORMAT",
    "ReferenceError",
    "ReferenceRecord",
    "check_reference",
    "default_length_range",
    "drive_reference",
    "home_command",
    "load_reference",
    "make_reference",
    "save_reference",
    "write_atomic",
]

FORMAT: Final = "robocrane-reference/1"
"""The ``format`` field of a reference file."""
MIN_LENGTH_M: Final = 0.05
"""Shortest cable length a default software limit allows [m]."""
MAX_LENGTH_FACTOR: Final = 1.5
"""Default longest cable: this times the longest cable at the home pose."""


class ReferenceError(RobocraneError):
    """A reference file is missing, unreadable or does not fit the profile."""


@dataclass(frozen=True)
class ReferenceRecord:
    """The content of a reference file.

    Attributes:
        profile, model: the hardware profile's and the crane model's names.
        method: ``"at-home"`` or ``"homing"`` (with ``homing_method``).
        made_utc, saved_utc: when it was made, and when ``last_units`` was saved.
        node_ids, units_per_count, counts_per_m: what the counts mean (must match
            the profile and the model at start-up).
        reference_units: per drive its position at the reference [drive units].
        reference_lengths_m: per cable its length there [m].
        last_units: the drives' last known positions [drive units].
        homing_method: 0x6098 of a ``homing`` reference (0 otherwise).
    """

    profile: str
    model: str
    method: str
    made_utc: str
    node_ids: tuple[int, ...]
    units_per_count: tuple[float, ...]
    counts_per_m: tuple[float, ...]
    reference_units: tuple[int, ...]
    reference_lengths_m: tuple[float, ...]
    last_units: tuple[int, ...]
    saved_utc: str = ""
    homing_method: int = 0

    def to_json(self) -> str:
        data: dict[str, Any] = {"format": FORMAT, **asdict(self)}
        return json.dumps(data, indent=1) + "\n"


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file beside it, flushed to disk,
    then renamed over ``path`` (readers see the old content or the new, never a part)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def save_reference(path: str | Path, record: ReferenceRecord) -> None:
    """Write ``record`` to ``path`` atomically."""
    write_atomic(path, record.to_json())


def _six(data: dict[str, Any], key: str, file: str, kind: type) -> tuple[Any, ...]:
    v = data.get(key)
    if (not isinstance(v, list) or len(v) != 6
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
            or not all(math.isfinite(float(x)) for x in v)):
        raise ReferenceError(f"{file}: {key}: must be an array of 6 numbers, got {v!r}")
    if kind is int and not all(isinstance(x, int) for x in v):
        raise ReferenceError(f"{file}: {key}: must be 6 integers, got {v!r}")
    return tuple(kind(x) for x in v)


def load_reference(path: str | Path) -> ReferenceRecord:
    """Read a reference file.

    Raises:
        ReferenceError: missing, not JSON, another format, or a malformed field
            (the message names the file and the field).
    """
    file = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReferenceError(f"{file}: no reference file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReferenceError(f"{file}: not a readable reference file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ReferenceError(f"{file}: format: expected {FORMAT!r}, got {got!r}")
    for key in ("profile", "model", "method", "made_utc"):
        if not isinstance(data.get(key), str):
            raise ReferenceError(f"{file}: {key}: must be a string")
    if data["method"] not in ("at-home", "homing"):
        raise ReferenceError(f"{file}: method: must be \"at-home\" or \"homing\"")
    return ReferenceRecord(
        profile=data["profile"], model=data["model"], method=data["method"],
        made_utc=data["made_utc"], saved_utc=str(data.get("saved_utc", "")),
        node_ids=_six(data, "node_ids", file, int),
        units_per_count=_six(data, "units_per_count", file, float),
        counts_per_m=_six(data, "counts_per_m", file, float),
        reference_units=_six(data, "reference_units", file, int),
        reference_lengths_m=_six(data, "reference_lengths_m", file, float),
        last_units=_six(data, "last_units", file, int),
        homing_method=int(data.get("homing_method", 0)),
    )


def make_reference(profile: HardwareProfile, crane: Crane, positions_units: Sequence[int],
                   *, homed: bool = False) -> ReferenceRecord:
    """A reference from the drives' positions now [drive units].

    ``homed=False`` (``at-home``): the crane stands at the model's home pose, so each
    position is the home pose's cable length. ``homed=True``: the drives have just
    homed, so position 0x607C (0) is the homing mark at ``homing_lengths_m``.
    """
    co, ref = profile.drives.canopen, profile.reference
    if co is None or ref is None or crane.encoders is None:
        raise ReferenceError(f"{profile.source}: a reference needs canopen drives and a model "
                             "with [encoders]")
    pos = tuple(int(p) for p in positions_units)
    if homed:
        if ref.homing_lengths_m is None:
            raise ReferenceError(f"{profile.source}: reference.homing_lengths_m: missing")
        units: tuple[int, ...] = (0,) * 6
        lengths = tuple(float(x) for x in ref.homing_lengths_m)
    else:
        units = pos
        lengths = tuple(float(x) for x in crane.cable_lengths(crane.home))
    now = _utc()
    return ReferenceRecord(
        profile=profile.name, model=crane.name, method=ref.method, made_utc=now,
        node_ids=tuple(co.node_ids), units_per_count=tuple(co.units_per_count),
        counts_per_m=tuple(float(x) for x in crane.encoders.counts_per_m),
        reference_units=units, reference_lengths_m=lengths, last_units=pos, saved_utc=now,
        homing_method=ref.homing_method if homed else 0)


def home_command(profile: HardwareProfile) -> str:
    """The command that makes a reference for ``profile``."""
    at_home = profile.reference is not None and profile.reference.method == "at-home"
    return (f"robocrane home --hw {profile.source}" + (" --at-home" if at_home else ""))


def check_reference(record: ReferenceRecord, profile: HardwareProfile, crane: Crane,
                    positions_units: Sequence[int], file: str = "") -> str:
    """What is wrong with using ``record`` now ("" when it is valid).

    It must have been made for this profile's node ids and scaling and this model's
    encoders, and every drive must be within ``reference.tolerance_m`` of cable of
    its last saved position.
    """
    co, ref = profile.drives.canopen, profile.reference
    how = f"make a new one with `{home_command(profile)}`"
    where = file or (ref.file if ref else "the reference")
    if co is None or ref is None or crane.encoders is None:
        return "the profile has no canopen drives or the model no [encoders]"
    cpm = tuple(float(x) for x in crane.encoders.counts_per_m)
    for what, have, want in (("node ids", record.node_ids, tuple(co.node_ids)),
                             ("units_per_count", record.units_per_count,
                              tuple(co.units_per_count)),
                             ("counts_per_m", record.counts_per_m, cpm)):
        if not np.allclose(have, want, rtol=1e-9, atol=0):
            return (f"{where} was made with {what} {list(have)}, the profile and model now "
                    f"say {list(want)}: {how}")
    for i, (p, last) in enumerate(zip(positions_units, record.last_units, strict=True)):
        moved_m = abs(int(p) - last) / (co.units_per_count[i] * abs(cpm[i]))
        if moved_m > ref.tolerance_m:
            return (f"drive {i + 1} (node {co.node_ids[i]}) is {moved_m:.3f} m of cable from "
                    f"where {where} last saw it (a power cycle, or moved while not "
                    f"supervised; reference.tolerance_m = {ref.tolerance_m:g}): {how}")
    return ""


def default_length_range(crane: Crane) -> tuple[float, float]:
    """The cable-length range of software position limits when the profile gives none [m].

    The crane model has no cable-length range of its own: the shortest is the
    model's safety distance below the upper plane (a cable cannot be shorter
    than that distance), at least :data:`MIN_LENGTH_M`; the longest
    :data:`MAX_LENGTH_FACTOR` times the longest cable at the home pose.
    """
    home = np.asarray(crane.cable_lengths(crane.home))
    lo = max(MIN_LENGTH_M, float(crane.safety.min_plane_distance_m))
    return lo, float(MAX_LENGTH_FACTOR * home.max())


def drive_reference(record: ReferenceRecord, crane: Crane,
                    limits_m: tuple[float, float] | None) -> DriveReference:
    """The driver's offsets (and software limits, in interface counts) of ``record``."""
    from robocrane.devices.canopen402 import DriveReference

    home = np.asarray(crane.cable_lengths(crane.home))
    offsets = []
    limits = []
    for i in range(6):
        k, u = record.counts_per_m[i], record.units_per_count[i]
        offsets.append(round(record.reference_units[i] / u
                             - k * (record.reference_lengths_m[i] - home[i])))
        if limits_m is not None:
            a, b = (round(k * (length - home[i])) for length in limits_m)
            limits.append((min(a, b), max(a, b)))
    return DriveReference(tuple(offsets), tuple(limits) if limits_m is not None else None)


def with_positions(record: ReferenceRecord, positions_units: Sequence[int]) -> ReferenceRecord:
    """``record`` with new last known positions (stamped now)."""
    return replace(record, last_units=tuple(int(p) for p in positions_units), saved_utc=_utc())
