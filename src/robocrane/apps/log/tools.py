"""``robocrane log info`` and ``robocrane log export``: what a session log holds.

:func:`log_info` summarises a log (duration, cycles, channels and their message
counts, faults, the tension range, drops, whether the file ended properly);
:func:`export_csv` writes one CSV per robocrane channel (nested fields flattened:
``lengths.measured_m`` → ``measured_m_1..6``) and :func:`export_npz` one ``.npz``
with an array per channel field (``crane_lengths.measured_m``). Foxglove's
channels (``/tf``, ``/scene``) are left out of both.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from robocrane import _io
from robocrane.apps.log.reader import SessionLog, read_log


def log_info(path: str | Path) -> dict[str, Any]:
    """A JSON-ready summary of a session log."""
    log = read_log(path)
    p = Path(log.path)
    status = log.messages.get("/controller/status", [])
    tensions = log.messages.get("/crane/tensions", [])
    which = next((k for k in ("true_n", "load_cells_n", "model_n")
                  if tensions and tensions[0].get(k) is not None), None)
    t_range = None
    if which is not None:
        arr = log.series("/crane/tensions", which)
        if np.isfinite(arr).any():
            t_range = [float(np.nanmin(arr)), float(np.nanmax(arr))]
    stats = log.messages.get("/log/stats", [])
    faults = [{"t_s": m["t_s"], "fault": m["fault"]}
              for m in log.messages.get("/controller/faults", []) if m.get("fault")]
    s = log.session
    return {
        "file": str(p), "bytes": p.stat().st_size, "complete": log.complete,
        "recovered": not log.complete, "problem": log.problem,
        "kind": s.get("kind"), "model": s.get("model"), "hw": s.get("hw"),
        "payload_kg": s.get("payload_mass_kg"), "started": s.get("started"),
        "cycles": len(status), "duration_s": log.duration_s,
        "channels": {t: len(v) for t, v in sorted(log.messages.items())},
        "schemas": dict(sorted(log.schemas.items())),
        "faults": faults,
        "modes": sorted({m.get("mode", "") for m in status}),
        "final_mode": status[-1]["mode"] if status else None,
        "commands": [m["name"] for m in log.messages.get("/operator/command", [])],
        "tension_source": which, "tension_range_n": t_range,
        "dropped_rows": stats[-1]["dropped_rows"] if stats else None,
        "dropped_events": stats[-1]["dropped_events"] if stats else None,
        "metadata": sorted(log.metadata),
    }


def info_text(d: dict[str, Any]) -> str:
    lines = [f"{d['file']}: {d['kind']} session of {d['model']} ({d['hw']}), "
             f"{d['duration_s']:.3f} s, {d['cycles']} cycles, {d['bytes'] / 1e6:.2f} MB"
             + ("" if d["complete"] else f"  [RECOVERED: the file was cut short: "
                                         f"{d['problem'] or 'no summary'}]")]
    lines.append(f"  modes {', '.join(m for m in d['modes'] if m)}; final {d['final_mode']}; "
                 f"commands {', '.join(d['commands']) or '-'}")
    if d["tension_range_n"] is not None:
        lo, hi = d["tension_range_n"]
        lines.append(f"  tensions ({d['tension_source']}) {lo:.1f}..{hi:.1f} N")
    lines.append("  faults: " + ("; ".join(f"{f['t_s']:.3f} s {f['fault']}" for f in d["faults"])
                                 or "none"))
    lines.append(f"  dropped rows {d['dropped_rows']}, events {d['dropped_events']}")
    for t, n in d["channels"].items():
        lines.append(f"  {t:<24s} {n:8d}  {d['schemas'].get(t, '')}")
    return "\n".join(lines)


def _flatten(m: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in m.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, name + "."))
        elif isinstance(v, list) and v and not isinstance(v[0], dict | list | str):
            for i, x in enumerate(v):
                out[f"{name}_{i + 1}"] = x
        elif isinstance(v, list):
            out[name] = ";".join(map(str, v))
        else:
            out[name] = v
    return out


def _exported(log: SessionLog) -> list[str]:
    return [t for t in sorted(log.messages) if not log.schemas.get(t, "").startswith("foxglove.")
            and log.messages[t]]


def _file_name(topic: str) -> str:
    return topic.strip("/").replace("/", "_") or "root"


def export_csv(path: str | Path, out_dir: str | Path, force: bool = False) -> list[Path]:
    """One CSV per channel into ``out_dir``; returns the files."""
    log = read_log(path)
    d = Path(out_dir)
    targets = {t: d / f"{_file_name(t)}.csv" for t in _exported(log)}
    _io.claim_all(list(targets.values()), force)
    written = []
    for topic, target in targets.items():
        rows = [_flatten(m) for m in log.messages[topic]]
        cols: dict[str, None] = {}
        for r in rows:
            for k in r:
                cols.setdefault(k, None)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(cols), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        written.append(_io.write_text(target, buf.getvalue()))
    return written


def export_npz(path: str | Path, out: str | Path, force: bool = False) -> Path:
    """Every numeric channel field as an array ``channel.field`` in one ``.npz``."""
    log = read_log(path)
    _io.claim_all([Path(out)], force)
    arrays: dict[str, np.ndarray] = {}
    for topic in _exported(log):
        msgs = log.messages[topic]
        keys = list(msgs[0])
        for k in keys:
            v = msgs[0][k]
            if isinstance(v, bool | int | float) or (isinstance(v, list) and v and all(
                    isinstance(x, int | float) or x is None for x in v)):
                arrays[f"{_file_name(topic)}.{k}"] = log.series(topic, k)
            elif isinstance(v, dict) and all(isinstance(x, int | float) for x in v.values()):
                for sub in v:
                    arrays[f"{_file_name(topic)}.{k}.{sub}"] = log.series(topic, f"{k}.{sub}")
            elif isinstance(v, str):
                arrays[f"{_file_name(topic)}.{k}"] = np.array([str(m.get(k, "")) for m in msgs])
    return _io.save_npz(out, arrays)


__all__ = ["export_csv", "export_npz", "info_text", "log_info"]
