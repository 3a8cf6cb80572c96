"""The host loop's side of the run-time command channel: :class:`HostLink`.

One object the host loop calls once per cycle, right after the step
(``run_servo(..., hooks=[link])``). It

* times the cycle and, every ``snapshot_every_s``, copies a snapshot of the
  controller into shared memory (:mod:`robocrane.apps.channel.snapshot`) for the
  panel process;
* every ``poll_every_s`` polls the command socket (:mod:`robocrane.apps.channel.
  server`) without waiting, and applies the commands that arrived — here, between two
  cycles, never from another thread — answering each with ``applied`` or the
  controller's :attr:`~robocrane.control.controller.Controller.refusal`.

Commands are the controller's own (:data:`robocrane.control.modes.COMMANDS`); a name
it does not know, or one whose numbers are out of range, is refused with a message
and nothing moves. When the session is recorded, every command is logged with its
source (``panel``, ``ctl``) through the recorder.

``tune`` requests (engineering mode) change the QP's *objective* weights — the
tracking weights per axis, the smoothness μ and the direction weight — in the cycle's
parameter record, which the objective's fill reads every cycle. Limits (tensions,
plane, clearance, speeds, the damper gain) are not tunable at run time.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from robocrane.apps.channel.checks import check_pose, target_pose
from robocrane.apps.channel.protocol import ChannelError
from robocrane.apps.channel.rundir import default_socket_path, runtime_dir
from robocrane.apps.channel.server import CommandServer, Peer
from robocrane.apps.channel.snapshot import SnapshotWriter
from robocrane.control.modes import (
    FRAME_NAMES,
    MAX_STIFFNESS_N_M,
    MODE_NAMES,
    describe_commands,
    numbers,
    valid_command,
)
from robocrane.poses import xyzrpy_from_pose

TUNABLE: dict[str, tuple[float, float]] = {
    "tracking_vx": (0.0, 1e4), "tracking_vy": (0.0, 1e4), "tracking_vz": (0.0, 1e4),
    "tracking_wx": (0.0, 1e4), "tracking_wy": (0.0, 1e4), "tracking_wz": (0.0, 1e4),
    "smoothness": (0.0, 1e3), "direction_weight": (1.0, 1e4),
}
"""The QP objective weights engineering mode may change, and their ranges."""
TRACKING_AXES = ("vx", "vy", "vz", "wx", "wy", "wz")


class HostLink:
    """The run-time command channel and the panel's snapshot (see the module docstring).

    Args:
        ctl: the controller (its commands are applied through it; a
            :class:`~robocrane.apps.log.recorder.RecordedController` is fine).
        socket_path: the command socket (default: :func:`default_socket_path`); None
            with ``listen=False`` for a snapshot without a socket (tests).
        recorder: the session recorder, when the run is recorded: commands are logged
            through it with their source, on the plain controller ``raw_ctl``.
        raw_ctl: the controller without its recording wrapper (with ``recorder``).
        snapshot_every_s, poll_every_s: how often a snapshot is published and the
            socket polled [s of controller time].
        on_command: called with ``(name, source, applied)`` after each command (the
            demo's operator takeover).
        info: extra fields for the ``hello`` reply (the model file, the payload's size).
    """

    def __init__(self, ctl: Any, *, socket_path: str | Path | None = None,
                 listen: bool = True, recorder: Any = None, raw_ctl: Any = None,
                 snapshot_every_s: float = 0.02, poll_every_s: float = 0.005,
                 on_command: Callable[[str, str, bool], None] | None = None,
                 info: dict[str, Any] | None = None) -> None:
        self.ctl = ctl
        self.raw_ctl = raw_ctl if raw_ctl is not None else ctl
        self.recorder = recorder
        self.on_command = on_command
        self.extra_info = dict(info or {})
        dt = float(ctl.dt)
        self.poll_every = max(1, round(poll_every_s / dt))
        self._countdown = 0
        rundir = runtime_dir()
        self.snapshot_path = rundir / f"snapshot-{os.getpid()}-{id(self):x}.bin"
        self.snapshot = SnapshotWriter(self.snapshot_path, ctl,
                                       every=max(1, round(snapshot_every_s / dt)))
        self.server: CommandServer | None = None
        self.socket_path: Path | None = None
        if listen:
            self.socket_path = Path(socket_path) if socket_path else default_socket_path()
            try:
                self.server = CommandServer(self.socket_path, self.handle)
            except ChannelError:
                self.snapshot.close()
                raise
        self.commands_applied = 0
        self.commands_refused = 0
        self.last_reply: dict[str, Any] = {}

    # -- the host loop's hook ----------------------------------------------------------
    def __call__(self, ctl: Any, st: Any) -> None:
        """Once per cycle, after the step (never raises)."""
        try:
            self.snapshot.cycle(st)
            self._countdown -= 1
            if self._countdown <= 0 and self.server is not None:
                self._countdown = self.poll_every
                self.server.poll()
        except Exception as exc:  # the loop must go on; say so once
            if not getattr(self, "_warned", False):
                self._warned = True
                print(f"robocrane: the command channel failed ({type(exc).__name__}: {exc}); "
                      "the controller goes on", file=sys.stderr)

    # -- requests --------------------------------------------------------------------------
    def handle(self, req: dict[str, Any], peer: Peer | None = None) -> dict[str, Any]:
        """Answer one request (see :mod:`robocrane.apps.channel.protocol`)."""
        op = req["op"]
        if op == "hello":
            if peer is not None and isinstance(req.get("client"), str):
                peer.name = f"{req['client'][:40]}-{peer.number}"
            return {"ok": True, "info": self.info()}
        if op == "status":
            return {"ok": True, "status": self.status()}
        source = str(req.get("source") or (peer.name if peer else "ctl"))[:60]
        if op == "tune":
            return self.tune(str(req["name"]), float(req["value"]), source)
        return self.apply(str(req["name"]), source)

    def apply(self, name: str, source: str = "ctl") -> dict[str, Any]:
        """Apply one command now, between cycles; the reply says what happened."""
        if not valid_command(name):
            self.commands_refused += 1
            return {"ok": False, "applied": False,
                    "error": f"unknown or malformed command {name!r} (commands: "
                             f"{describe_commands()}; numbers comma-separated, e.g. "
                             "rate:0.3 or goto:0.5,-0.2,4.6,0,0,0)"}
        ctl = self.raw_ctl
        failure = self._goto_blocked(name)
        try:
            ok = False if failure else bool(ctl.command(name))
        except Exception as exc:  # (a command the model cannot take)
            ok, failure = False, f"{name}: {exc}"
        if self.recorder is not None:
            self.recorder.command(name, ok, source)
        if ok:
            self.commands_applied += 1
        else:
            self.commands_refused += 1
        reply: dict[str, Any] = {"ok": True, "applied": ok, "command": name,
                                 "mode": ctl.mode.mode.label}
        if not ok:
            reply["refusal"] = failure or ctl.refusal or f"{name}: refused"
        self.last_reply = reply
        if self.on_command is not None:
            self.on_command(name, source, ok)
        return reply

    def _goto_blocked(self, name: str) -> str:
        """Why a go-to target must be refused beyond the controller's own check (its
        tensions and the upper plane): the obstacle clearance the QP keeps ("" if none)."""
        if not name.startswith("goto:"):
            return ""
        ctl = self.raw_ctl
        xyzrpy = numbers(name[5:], 6)
        if xyzrpy is None:
            return ""
        chk = check_pose(ctl.crane, target_pose(xyzrpy), ctl.payload_mass, ctl.cycle.coms[1],
                         ctl.clearance, float(ctl.settings.clearance_m))
        return f"{name}: {'; '.join(chk.problems)}" if chk.problems else ""

    def tune(self, name: str, value: float, source: str = "engineering") -> dict[str, Any]:
        """Change one QP objective weight (:data:`TUNABLE`) in the cycle's records."""
        rng = TUNABLE.get(name)
        if rng is None:
            return {"ok": False, "applied": False,
                    "error": f"{name!r} is not tunable at run time (tunable: "
                             f"{', '.join(TUNABLE)}; limits never are)"}
        lo, hi = rng
        if not (math.isfinite(value) and lo <= value <= hi):
            return {"ok": True, "applied": False, "command": f"tune:{name}",
                    "refusal": f"{name}: {value:g} is not within [{lo:g}, {hi:g}]"}
        cycle = self.raw_ctl.cycle
        if name.startswith("tracking_"):
            cycle.weights[TRACKING_AXES.index(name[len("tracking_"):])] = value
        else:
            cycle.qp_params[name] = value
        print(f"robocrane: engineering: QP weight {name} := {value:g} (from {source})",
              file=sys.stderr)
        return {"ok": True, "applied": True, "command": f"tune:{name}={value:g}",
                "mode": self.raw_ctl.mode.mode.label}

    def info(self) -> dict[str, Any]:
        """What a client needs once: the model, payload, limits, settings, snapshot."""
        ctl = self.raw_ctl
        crane = ctl.crane
        s = ctl.settings
        params = ctl.cycle.qp_params
        qp = {name: float(params[name]) for name in (params.dtype.names or ())}
        weights = dict(zip(TRACKING_AXES, (float(w) for w in ctl.cycle.weights), strict=True))
        payload_half = None
        for body in getattr(ctl.clearance, "bodies", ()):
            if body.name == "payload":
                payload_half = [float(v) for v in np.asarray(body.geometry.halfSide)]
        sn = self.snapshot
        return {
            "model": crane.name, "model_source": str(crane.source), "dt_s": float(ctl.dt),
            "payload_mass_kg": float(ctl.payload_mass),
            "payload_com_m": [float(v) for v in ctl.cycle.coms[1]],
            "payload_half_extents_m": payload_half,
            "tools": list(ctl.tools), "frames": list(FRAME_NAMES), "modes": list(
                MODE_NAMES.values()),
            "t_min_n": float(crane.cables.t_min_n), "t_max_n": float(crane.cables.t_max_n),
            "t_alarm_n": qp.get("t_alarm_n"),
            "limits": {"rate": [0.0, 1.0], "rate_step": float(s.rate_step),
                       "force_setpoint_n": [0.0, float(s.force_range_n)],
                       "stiffness": [0.0, MAX_STIFFNESS_N_M]},
            "buttons": {str(k): v for k, v in s.buttons.items()},
            "qp": qp, "tracking_weights": weights, "tunable": list(TUNABLE),
            "gains": {"home_gain_1_s": s.home_gain_1_s,
                      "force_gain_m_s_per_n": float(s.force_gain(crane)),
                      "force_integral_s": s.force_integral_s,
                      "damping_ratio": s.damping_ratio, "output": s.output},
            "clearance_m": float(s.clearance_m),
            "snapshot": {"path": str(sn.path), "every_cycles": sn.every},
            "socket": str(self.socket_path) if self.socket_path else None,
            "pid": os.getpid(), **self.extra_info,
        }

    def status(self) -> dict[str, Any]:
        """The controller's status now (``robocrane ctl status``). The cycle's timing is
        not in it: statistics over thousands of cycles would cost the loop a few hundred
        µs; clients compute them from the snapshot's timing ring (:func:`status_timing`)."""
        ctl = self.raw_ctl
        st = ctl.status
        ms = ctl.mode
        out = st.as_dict()
        out.pop("timings_us", None)
        out.update(
            mode=ms.mode.label, frame=FRAME_NAMES[ms.frame], tool=ms.tool, rate=ms.rate,
            translate_only=ms.translate_only, force_setpoint_n=ms.force_setpoint_n,
            stiffness_n_m=ms.stiffness_n_m, stiffness_nm_rad=ms.stiffness_nm_rad,
            pose_estimate_xyzrpy=[float(v) for v in xyzrpy_from_pose(ctl.pose_est)],
            pose_command_xyzrpy=[float(v) for v in xyzrpy_from_pose(ctl.pose_cmd)],
            lengths_cmd_m=[float(v) for v in ctl.lengths_cmd],
            lengths_meas_m=[float(v) for v in ctl.lengths_meas],
            tensions_load_cells_n=[float(v) for v in ctl.t_meas],
            tensions_model_n=[float(v) for v in ctl.cycle.tensions_cmd],
            last_refusal=ms.refusal, events=[f"{t:.3f} s: {e}" for t, e in ms.events[-8:]],
            snapshot=str(self.snapshot.path),
            channel={"clients": [p.name for p in self.server.peers] if self.server else [],
                     "applied": self.commands_applied, "refused": self.commands_refused},
            cycle=int(ctl.number), dt_s=float(ctl.dt), wall_time=time.time(),
        )
        return out

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
            self.server = None
        self.snapshot.close()


def status_timing(status: dict[str, Any], dt_s: float, window_s: float = 10.0,
                  ) -> dict[str, Any]:
    """The cycle's timing over the last ``window_s`` (period and step median, p99,
    maximum; overruns), read from the snapshot a status names (in the client's process)."""
    from robocrane.apps.channel.snapshot import SnapshotReader

    try:
        reader = SnapshotReader(status["snapshot"], dt_s)
    except (KeyError, OSError, ValueError):
        return {}
    try:
        return reader.timing_stats(window_s)
    finally:
        reader.close()


__all__ = ["TUNABLE", "HostLink", "status_timing"]
