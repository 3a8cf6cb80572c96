"""The metadata a session log carries, and controller settings back from it.

Records (MCAP metadata, one JSON value each unless said otherwise):

* ``session`` (one JSON value per key): kind, argv, robocrane version, model
  name, payload mass/com/size, seed, start pose, hardware profile name, solver,
  duration, the timeline for scripted runs;
* ``model``: the model's name, file and TOML text;
* ``hardware_profile``: its name, file and TOML text;
* ``settings``: :class:`~robocrane.control.settings.ControllerSettings` as a dict;
* ``geometry``: exit and attachment points, tension limits, obstacles (the 3-D scene).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from robocrane.errors import RobocraneError


def _text(path: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return ""


def settings_dict(settings: Any) -> dict[str, Any]:
    """Controller settings as JSON-ready data (button keys as strings)."""
    d = dataclasses.asdict(settings)
    d["buttons"] = {str(k): v for k, v in d["buttons"].items()}
    return d


def settings_from_dict(data: dict[str, Any], overrides: dict[str, Any] | None = None) -> Any:
    """:class:`ControllerSettings` from :func:`settings_dict` data; fields this version no
    longer has are ignored, new ones take their defaults. ``overrides``: ``{"name":
    value}`` or ``{"qp.name": value}`` applied on top.

    Raises:
        RobocraneError: an override names no setting.
    """
    from robocrane.control.settings import ControllerSettings, QPWeights

    names = {f.name for f in dataclasses.fields(ControllerSettings)}
    qp_names = {f.name for f in dataclasses.fields(QPWeights)}
    kw = {k: v for k, v in data.items() if k in names}
    qp = {k: v for k, v in dict(kw.pop("qp", {}) or {}).items() if k in qp_names}
    for key, value in (overrides or {}).items():
        if key.startswith("qp."):
            if key[3:] not in qp_names:
                raise RobocraneError(f"--set {key}: no such QP weight "
                                     f"({', '.join(sorted(qp_names))})")
            qp[key[3:]] = value
        elif key in names and key != "qp":
            kw[key] = value
        else:
            raise RobocraneError(f"--set {key}: no such controller setting")
    if "buttons" in kw:
        kw["buttons"] = {int(k): str(v) for k, v in kw["buttons"].items()}
    for key in ("friction_coulomb_nm", "friction_viscous_nm_s"):
        if kw.get(key) is not None:
            kw[key] = tuple(float(x) for x in kw[key])
    if "tracking" in qp:
        qp["tracking"] = tuple(float(x) for x in qp["tracking"])
    return ControllerSettings(**kw, qp=QPWeights(**qp))


def session_metadata(*, kind: str, crane: Any, profile: Any, settings: Any,
                     payload_mass: float, payload_com: Any, solver: Any, seed: int | None = None,
                     start_pose: Any = None, payload_size: Any = None,
                     duration_s: float | None = None, timeline: Any = None,
                     sim_payload_mass: float | None = None,
                     extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The metadata records of a session (see the module docstring)."""
    import numpy as np

    from robocrane import __version__

    session: dict[str, Any] = {
        "kind": kind, "argv": list(sys.argv), "robocrane_version": __version__,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "model": crane.name,
        "model_file": str(crane.source), "payload_mass_kg": float(payload_mass),
        "payload_com_m": [float(x) for x in payload_com],
        "payload_size_m": None if payload_size is None else [float(x) for x in payload_size],
        "sim_payload_mass_kg": None if sim_payload_mass is None else float(sim_payload_mass),
        "seed": seed, "hw": getattr(profile, "name", ""),
        "hw_file": str(getattr(profile, "source", "")),
        "solver": solver if isinstance(solver, str) else getattr(solver, "name", str(solver)),
        "start_pose": None if start_pose is None else np.asarray(start_pose).tolist(),
        "duration_s": duration_s,
    }
    if timeline is not None:
        session["timeline"] = [[float(t), str(k), _plain(v)] for t, k, v in timeline]
    if extra:
        session.update(extra)
    return {
        "session": session,
        "model": {"name": crane.name, "file": str(crane.source), "toml": _text(crane.source)},
        "hardware_profile": {"name": getattr(profile, "name", ""),
                             "file": str(getattr(profile, "source", "")),
                             "toml": _text(str(getattr(profile, "source", "")))},
        "settings": settings_dict(settings),
    }


def _plain(v: Any) -> Any:
    import numpy as np

    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return list(v)
    return v


__all__ = ["session_metadata", "settings_dict", "settings_from_dict"]
