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
    value}`` or, for a nested record, ``{"qp.name": value}`` / ``{"supervision.name":
    value}``, applied on top.

    Raises:
        RobocraneError: an override names no setting.
    """
    from robocrane.control.settings import ControllerSettings

    return _build(ControllerSettings, dict(data), overrides or {}, "")


def _build(cls: Any, data: dict[str, Any], overrides: dict[str, Any], prefix: str) -> Any:
    """A dataclass ``cls`` from ``data`` (nested dataclasses from nested dicts, lists as
    tuples where the default is a tuple), with the dotted ``overrides`` under ``prefix``."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in overrides:
        if key.startswith(prefix):
            head = key[len(prefix):].split(".", 1)[0]
            if head not in fields:
                where = f"{prefix.rstrip('.')} " if prefix else ""
                raise RobocraneError(f"--set {key}: no such {where}setting "
                                     f"({', '.join(sorted(fields))})")
    kw: dict[str, Any] = {}
    for name, f in fields.items():
        default = (f.default_factory() if f.default_factory is not dataclasses.MISSING
                   else f.default)
        value = data.get(name, dataclasses.MISSING)
        if dataclasses.is_dataclass(default):
            sub = value if isinstance(value, dict) else {}
            kw[name] = _build(type(default), sub, overrides, f"{prefix}{name}.")
            continue
        if f"{prefix}{name}" in overrides:
            value = overrides[f"{prefix}{name}"]
        if value is dataclasses.MISSING:
            continue
        if isinstance(default, tuple) or (name.startswith("friction_") and value is not None):
            value = tuple(float(x) for x in value)
        if name == "buttons":
            value = {int(k): str(v) for k, v in value.items()}
        kw[name] = value
    return cls(**kw)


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
