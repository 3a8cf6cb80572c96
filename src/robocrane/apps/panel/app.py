"""The operator's front panel: a web page served by viser from its own process.

It is a client of the run-time command channel (:mod:`robocrane.apps.channel`): it reads
the controller's snapshots from shared memory and sends commands over the socket; the
controller's loop never waits for it. The page (one per browser, after the seed's Fig. 6):

* left: the status line (mode, latched fault and its reset, stale input and link state,
  cycle timing), who holds control, the mode and command buttons (the current ones lit),
  the rate, force set-point and stiffness gains, the go-to preview, the gains (read-only
  unless engineering mode is on);
* middle: the 3-D view (:mod:`robocrane.apps.panel.scene`);
* right: the scopes, a sliding 10 s window.

One browser holds control at a time (:class:`~robocrane.apps.panel.logic.ControlLock`);
the others watch, their command buttons disabled, and see who holds it.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import socket
import sys
import threading
import time
from typing import Any

import numpy as np

from robocrane.apps.channel.checks import (
    PoseCheck,
    check_path,
    check_pose,
    extrapolate,
    goto_command,
    parse_target,
    target_pose,
)
from robocrane.apps.channel.client import ChannelClient
from robocrane.apps.channel.protocol import ChannelError
from robocrane.apps.channel.snapshot import SnapshotReader
from robocrane.apps.panel.logic import (
    BUTTONS,
    ControlLock,
    ScopeBuffer,
    format_pose,
    lit_buttons,
    mode_line,
    row_mode,
)
from robocrane.apps.panel.scene import CraneScene
from robocrane.control.modes import Mode
from robocrane.poses import xyzrpy_from_pose

UPDATE_HZ = 10.0
"""The 3-D view and the status line are refreshed this often [Hz]."""
SCOPE_HZ = 4.0
"""The scopes are redrawn this often [Hz]."""
LINK_STALE_S = 1.0
"""No snapshot for this long: the link to the controller is shown lost [s]."""
CABLE_COLOURS = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4")


def _html_escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


class ClientPanel:
    """One browser's page (its GUI handles and its preview)."""

    def __init__(self, app: PanelApp, client: Any) -> None:
        import viser.uplot as up

        self.app = app
        self.client = client
        self.id = int(client.client_id)
        self.preview: tuple[Any, PoseCheck, list[str]] | None = None
        self.editing_until = 0.0
        info = app.info
        gui = client.gui
        gui.configure_theme(control_width="large", show_share_button=False,
                            show_logo=False, brand_color=(40, 90, 170))
        gui.main_panel.dock_left()
        gui.set_panel_label(f"robocrane · {info['model']}")
        self.status = gui.add_html("<div id='rc-status'>connecting…</div>")
        self.message = gui.add_html("<div id='rc-message'></div>")
        with gui.add_folder("Control"):
            self.holder = gui.add_html("")
            self.take = gui.add_button("Take control", icon="lock-open")
            self.release = gui.add_button("Release control", icon="lock")
            self.reset = gui.add_button("Reset fault", color="red", icon="refresh",
                                        hint="clear a latched fault or a stop")
        self.take.on_click(lambda e: self._take(e))
        self.release.on_click(lambda e: self._release(e))
        self.reset.on_click(lambda e: self._send(e, "reset"))
        self.buttons = []
        with gui.add_folder("Modes and commands"):
            for b in BUTTONS:
                h = gui.add_button(b.label, hint=f"{b.command}: {b.hint}")
                h.on_click(lambda e, cmd=b.command: self._send(e, cmd))
                self.buttons.append(h)
        lim = info["limits"]
        with gui.add_folder("Rate and set-points"):
            self.rate = gui.add_slider("Rate cp", min=0.0, max=1.0, step=0.05,
                                       initial_value=0.5)
            self.force = gui.add_number("Force set-point [N]", initial_value=200.0,
                                        min=1.0, max=float(lim["force_setpoint_n"][1]),
                                        step=10.0)
            self.kt = gui.add_number("Stiffness KT [N/m]", initial_value=2e4, min=1.0,
                                     max=float(lim["stiffness"][1]), step=1000.0)
            self.kr = gui.add_number("Stiffness KR [N·m/rad]", initial_value=2e4, min=1.0,
                                     max=float(lim["stiffness"][1]), step=1000.0)
        self.rate.on_update(lambda e: self._parameter(e, f"rate:{float(self.rate.value):g}"))
        self.force.on_update(lambda e: self._parameter(
            e, f"force-setpoint:{float(self.force.value):g}"))
        self.kt.on_update(lambda e: self._parameter(
            e, f"stiffness-gains:{float(self.kt.value):g},{float(self.kr.value):g}"))
        self.kr.on_update(lambda e: self._parameter(
            e, f"stiffness-gains:{float(self.kt.value):g},{float(self.kr.value):g}"))
        with gui.add_folder("Go to a pose (preview first)"):
            self.target = gui.add_text("Target X Y Z [m] RX RY RZ [deg]", initial_value="")
            self.use_current = gui.add_button("Use the current pose")
            self.preview_button = gui.add_button("Preview target", color="orange",
                                                 icon="eye")
            self.confirm = gui.add_button("Confirm go-to", color="green", disabled=True,
                                          icon="player-play")
            self.clear = gui.add_button("Clear preview")
            self.preview_html = gui.add_html("<div id='rc-preview'></div>")
            self.ahead = gui.add_checkbox("Preview 1 s ahead", initial_value=False,
                                          hint="the current command extrapolated 1 s ahead")
            self.ahead_html = gui.add_html("<div id='rc-ahead'></div>")
        self.use_current.on_click(lambda e: self._use_current())
        self.preview_button.on_click(lambda e: self._preview(e))
        self.confirm.on_click(lambda e: self._confirm(e))
        self.clear.on_click(lambda e: self._clear_preview())
        with gui.add_folder("Gains", expand_by_default=False):
            self.gains = gui.add_html(self._gains_html())
            self.engineering = gui.add_checkbox("Engineering mode", initial_value=False,
                                                hint="unlock the QP's objective weights")
            self.tunables: dict[str, Any] = {}
            current = {**{f"tracking_{k}": v for k, v in info["tracking_weights"].items()},
                       **info["qp"]}
            for name in info["tunable"]:
                h = gui.add_number(name, initial_value=float(current.get(name, 0.0)),
                                   min=0.0, step=0.01, visible=False)
                h.on_update(lambda e, n=name: self._tune(e, n))
                self.tunables[name] = h
        self.engineering.on_update(lambda e: self._engineering())
        # the scopes, on the right
        panel = gui.add_panel()
        tmin, tmax = info["t_min_n"], info["t_max_n"]
        alarm = info.get("t_alarm_n") or tmax
        self.alarm = float(alarm)
        x = np.array([-1.0, 0.0])
        z2 = np.zeros(2)
        scales = {"x": up.Scale(time=False, auto=True)}

        def series(labels: list[str], colours: list[str], dashes: list[bool] | None = None,
                   ) -> tuple[Any, ...]:
            out = [up.Series(label="t [s]")]
            for i, (lab, col) in enumerate(zip(labels, colours, strict=True)):
                s: dict[str, Any] = {"label": lab, "stroke": col, "width": 1.5}
                if dashes and dashes[i]:
                    s["dash"] = [6, 4]
                out.append(up.Series(**s))  # type: ignore[typeddict-item]
            return tuple(out)

        with panel.add_tab("Scopes", icon="chart-line"):
            self.scope_lengths = gui.add_uplot(
                (x, *[z2] * 12), series(
                    [f"L{i + 1} cmd" for i in range(6)] + [f"L{i + 1} meas" for i in range(6)],
                    list(CABLE_COLOURS) * 2, [False] * 6 + [True] * 6),
                title="cable lengths − measured at window start [mm] (solid cmd, dashed meas)",
                aspect=1.6, legend=up.Legend(show=False), scales=scales)
            self.scope_tensions = gui.add_uplot(
                (x, *[z2] * 9), series(
                    [f"t{i + 1}" for i in range(6)] + ["t_min", "t_max", "alarm"],
                    [*CABLE_COLOURS, "#000000", "#cc0000", "#ff8800"],
                    [False] * 6 + [True] * 3),
                title=f"tensions [N] (t_min {tmin:g}, t_max {tmax:g}, alarm {alarm:g})",
                aspect=1.6, legend=up.Legend(show=False), scales=scales)
            self.scope_position = gui.add_uplot(
                (x, z2, z2, z2), series(["Δx", "Δy", "Δz"], ["#d62728", "#2ca02c", "#1f77b4"]),
                title="platform position − window start [mm]", aspect=1.8, scales=scales)
            self.scope_orientation = gui.add_uplot(
                (x, z2, z2, z2), series(["Δrx", "Δry", "Δrz"],
                                        ["#d62728", "#2ca02c", "#1f77b4"]),
                title="platform orientation − window start [deg]", aspect=1.8, scales=scales)
            self.scope_stamp = gui.add_html("<div id='rc-scopes'></div>")
            self.scope_force = gui.add_uplot(
                (x, z2, z2), series(["Fz", "set-point"], ["#1f77b4", "#000000"],
                                    [False, True]),
                title="contact force [N]", aspect=1.8, scales=scales)
        panel.dock_right()
        panel.set_width(460)

    # -- actions -----------------------------------------------------------------------
    def _note(self, text: str, error: bool = False) -> None:
        colour = "#b00020" if error else "#1b5e20"
        self.message.content = (f"<div id='rc-message' style='color:{colour};font-size:0.85em'>"
                                f"{_html_escape(text)}</div>")
        self.client.add_notification("refused" if error else "robocrane", text,
                                     auto_close_seconds=6.0 if error else 2.5,
                                     color="red" if error else "green")

    def _take(self, e: Any) -> None:
        ok, why = self.app.lock.take(self.id)
        self._note("you hold control" if ok else why, error=not ok)
        self.app.refresh_holders()

    def _release(self, e: Any) -> None:
        self.app.lock.release(self.id)
        self._note("control released")
        self.app.refresh_holders()

    def _send(self, e: Any, command: str) -> dict[str, Any] | None:
        if e is not None and getattr(e, "client", None) is None:
            return None  # (our own assignment, not a click)
        reply = self.app.command(self.id, command)
        if reply.get("applied"):
            self._note(f"{command}: applied (mode {reply.get('mode')})")
        else:
            self._note(str(reply.get("refusal") or reply.get("error")), error=True)
        return reply

    def _parameter(self, e: Any, command: str) -> None:
        if getattr(e, "client", None) is None:
            return
        self.editing_until = time.monotonic() + 1.5
        reply = self._send(e, command)
        if reply is not None and not reply.get("applied"):
            self.editing_until = 0.0  # (show the controller's value again)

    def _tune(self, e: Any, name: str) -> None:
        if getattr(e, "client", None) is None:
            return
        if not self.engineering.value:
            self._note("switch engineering mode on to change the QP weights", error=True)
            return
        reply = self.app.tune(self.id, name, float(self.tunables[name].value))
        if reply.get("applied"):
            self._note(f"{name} := {float(self.tunables[name].value):g}")
        else:
            self._note(str(reply.get("refusal") or reply.get("error")), error=True)

    def _engineering(self) -> None:
        on = bool(self.engineering.value)
        for h in self.tunables.values():
            h.visible = on

    def _use_current(self) -> None:
        row = self.app.row
        if row is not None:
            pose = np.asarray(row["pose_cmd"]).reshape(4, 4)
            self.target.value = format_pose(xyzrpy_from_pose(pose))

    def _preview(self, e: Any) -> None:
        xyzrpy, why = parse_target(str(self.target.value))
        if xyzrpy is None:
            self.preview = None
            self.confirm.disabled = True
            self.app.scene.show_ghost(None)
            self._preview_text([f"bad target: {why}"], ok=False)
            self._note(f"bad target: {why}", error=True)
            return
        pose = target_pose([float(v) for v in xyzrpy])
        chk, path = self.app.check(pose)
        self.preview = (xyzrpy, chk, path)
        self.app.scene.show_ghost(pose, chk.tensions)
        if chk.ok:
            m = np.nanmin(chk.margins)
            lines = [f"reachable: smallest tension margin {m:.0f} N (cable "
                     f"{int(np.nanargmin(chk.margins)) + 1})", *path]
            self._preview_text(lines, ok=True, warn=bool(path))
            self.confirm.disabled = False
        else:
            self._preview_text(chk.problems + path, ok=False)
            self.confirm.disabled = True
            self._note("the target is not reachable: " + "; ".join(chk.problems), error=True)

    def _preview_text(self, lines: list[str], ok: bool, warn: bool = False) -> None:
        colour = "#1b5e20" if ok and not warn else "#8a6d00" if ok else "#b00020"
        head = "✓ " if ok else "✗ "
        items = "".join(f"<li>{_html_escape(x)}</li>" for x in lines)
        self.preview_html.content = (f"<div id='rc-preview' style='color:{colour};"
                                     f"font-size:0.85em'>{head}<ul>{items}</ul></div>")

    def _confirm(self, e: Any) -> None:
        if self.preview is None or not self.preview[1].ok:
            self._note("preview a reachable target first", error=True)
            return
        xyzrpy = self.preview[0]
        reply = self._send(e, goto_command(xyzrpy))
        if reply is not None and reply.get("applied"):
            self.confirm.disabled = True

    def _clear_preview(self) -> None:
        self.preview = None
        self.confirm.disabled = True
        self.preview_html.content = "<div id='rc-preview'></div>"
        self.app.scene.show_ghost(None)

    def _gains_html(self) -> str:
        info = self.app.info
        rows = [(k, v) for k, v in info["qp"].items()]
        rows += [(f"tracking {k}", v) for k, v in info["tracking_weights"].items()]
        rows += list(info["gains"].items())
        cells = "".join(f"<tr><td>{_html_escape(str(k))}</td><td style='text-align:right'>"
                        f"{v:.4g}</td></tr>" if isinstance(v, float | int) else
                        f"<tr><td>{_html_escape(str(k))}</td><td>{_html_escape(str(v))}</td>"
                        "</tr>" for k, v in rows)
        return f"<table style='font-size:0.75em;width:100%'>{cells}</table>"

    # -- refresh -------------------------------------------------------------------------
    def refresh(self, row: dict[str, Any] | None, text: dict[str, Any], stats: dict[str, Any],
                link: str) -> None:
        may, _why = self.app.lock.may_command(self.id)
        self.holder.content = (f"<div id='rc-holder' style='font-size:0.85em'>control: "
                               f"{_html_escape(self.app.lock.describe(self.id))}</div>")
        for h in self.buttons:
            h.disabled = not may
        self.take.disabled = may
        self.release.disabled = not may
        if row is None:
            self.status.content = f"<div id='rc-status'>waiting for the controller… {link}</div>"
            return
        lit = lit_buttons(row)
        for h, on, b in zip(self.buttons, lit, BUTTONS, strict=True):
            want = ("red" if b.command == "stop" else "green") if on else None
            if h.color != want:
                h.color = want
        mode = row_mode(row)
        latched = mode.latched
        self.reset.disabled = not (may and latched)
        fault = str(text.get("fault") or "")
        parts = [f"<b id='rc-mode'>{_html_escape(mode_line(row, str(text.get('tool', ''))))}"
                 "</b>"]
        if fault:
            parts.append(f"<span style='color:#b00020'>FAULT (latched): "
                         f"{_html_escape(fault)} — press Reset fault</span>")
        elif mode == Mode.STOPPED:
            parts.append("<span style='color:#b00020'>stopped — Reset, then Servo on</span>")
        stale = bool(row["stale_input"])
        inp = "<span style='color:#b00020'>stale</span>" if stale else "live"
        parts.append(f"input: {inp} · link: {link}")
        if "period_median_us" in stats:
            parts.append(f"cycle: median {stats['step_median_us']:.0f} µs, p99 "
                         f"{stats['step_p99_us']:.0f} µs; period p99 "
                         f"{stats['period_p99_us']:.0f} µs, max "
                         f"{stats['period_max_us'] / 1000:.1f} ms; overruns "
                         f"{stats['overruns']}")
        parts.append(f"margin {float(row['min_margin_n']):.0f} N (cable "
                     f"{int(row['limiting_cable']) + 1}) · Fz {float(row['force_z_n']):.0f} N")
        if text.get("script"):
            parts.append(f"script: {_html_escape(str(text['script']))}")
        self.status.content = ("<div id='rc-status' style='font-size:0.85em'>"
                               + "<br>".join(parts) + "</div>")
        if time.monotonic() > self.editing_until:
            for h, v in ((self.rate, float(row["rate"])),
                         (self.force, float(row["force_setpoint_n"])),
                         (self.kt, float(row["stiffness_n_m"])),
                         (self.kr, float(row["stiffness_nm_rad"]))):
                if abs(float(h.value) - v) > 1e-9:
                    h.value = v
        for h in (self.rate, self.force, self.kt, self.kr, self.target):
            h.disabled = not may
        for h in self.tunables.values():
            h.disabled = not may
        self.preview_button.disabled = not may
        if not may:
            self.confirm.disabled = True
        if not self.target.value:
            self._use_current()

    def draw_scopes(self, s: dict[str, Any]) -> None:
        if not s:
            return
        t = s["t"]
        n = len(t)
        self.scope_lengths.data = (t, *s["lengths_cmd_mm"].T, *s["lengths_meas_mm"].T)
        info = self.app.info
        self.scope_tensions.data = (t, *s["tensions_n"].T, np.full(n, info["t_min_n"]),
                                    np.full(n, info["t_max_n"]), np.full(n, self.alarm))
        self.scope_position.data = (t, *s["position_mm"].T)
        self.scope_orientation.data = (t, *s["orientation_deg"].T)
        self.scope_force.data = (t, s["force_n"], s["force_setpoint_n"])
        self.scope_stamp.content = (f"<div id='rc-scopes' style='font-size:0.75em'>{n} samples "
                                    f"over {-float(t[0]):.1f} s, newest at controller time "
                                    f"{float(s['t_newest']):.2f} s</div>")

    def show_ahead(self, lines: list[str] | None) -> None:
        if lines is None:
            self.ahead_html.content = "<div id='rc-ahead'></div>"
            return
        ok = not lines
        body = "in 1 s at this command: clear" if ok else (
            "in 1 s at this command: " + "; ".join(lines))
        colour = "#1b5e20" if ok else "#b00020"
        self.ahead_html.content = (f"<div id='rc-ahead' style='color:{colour};font-size:0.85em'>"
                                   f"{_html_escape(body)}</div>")


class PanelApp:
    """The panel server (see the module docstring).

    Args:
        socket_path: the controller's command socket.
        host, port: where the page is served (loopback by default).
        connect_timeout_s: how long to wait for the controller's first answer.
    """

    def __init__(self, socket_path: str, host: str = "127.0.0.1", port: int = 8080,
                 connect_timeout_s: float = 60.0) -> None:
        _require_free_port(host, port)  # (before anything: a panel that cannot serve quits)
        import viser

        from robocrane.control.clearance import ClearanceModel
        from robocrane.model import load_crane

        self.channel = ChannelClient(socket_path, timeout_s=connect_timeout_s)
        hello = self.channel.request("hello", client="panel")
        if not hello.get("ok"):
            raise ChannelError(f"the controller refused the panel: {hello.get('error')}")
        self.channel.timeout_s = 5.0
        self.channel.sock.settimeout(5.0)
        self.info = info = hello["info"]
        self.crane = crane = load_crane(info["model_source"])
        self.snap = SnapshotReader(info["snapshot"]["path"], float(info["dt_s"]))
        half = info.get("payload_half_extents_m")
        com = np.asarray(info["payload_com_m"], dtype=np.float64)
        self.payload_mass = float(info["payload_mass_kg"])
        self.payload_com = com
        self.clearance_m = float(info["clearance_m"])
        self.clearance = ClearanceModel(crane, None if half is None else np.asarray(half), com,
                                        every=1, period_s=float(info["dt_s"]))
        self.lock = ControlLock()
        self._check_lock = threading.Lock()  # (one clearance model: one check at a time)
        self.scopes = ScopeBuffer(self.snap.layout)
        self.row: dict[str, Any] | None = None
        self._rows_seen = max(0, self.snap.rows_written - 10 * 50)
        self._panels: dict[int, ClientPanel] = {}
        self._panels_lock = threading.Lock()
        self._stop = threading.Event()
        self._parent = os.getppid()
        with contextlib.redirect_stdout(sys.stderr):  # (viser's banner: stdout is ours)
            self.server = viser.ViserServer(host=host, port=port, label="robocrane",
                                            verbose=False)
        if port and self.server.get_port() != port:  # (another server since the check)
            self.server.stop()
            raise OSError(f"port {port} is in use")
        self.scene = CraneScene(self.server.scene, crane, half, com, self.payload_mass)
        h = float(crane.home[2, 3])
        self.server.initial_camera.position = (h * 1.3, -h * 1.3, -h * 0.45)
        self.server.initial_camera.look_at = (0.0, 0.0, h * 0.7)
        self.server.initial_camera.up = (0.0, 0.0, -1.0)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self.url = f"http://{host}:{self.server.get_port()}/"

    # -- browsers -----------------------------------------------------------------------
    def _connect(self, client: Any) -> None:
        self.lock.connect(int(client.client_id), f"browser {client.client_id}")
        panel = ClientPanel(self, client)
        with self._panels_lock:
            self._panels[panel.id] = panel
        self.refresh_holders()

    def _disconnect(self, client: Any) -> None:
        self.lock.disconnect(int(client.client_id))
        with self._panels_lock:
            self._panels.pop(int(client.client_id), None)
        self.refresh_holders()

    def panels(self) -> list[ClientPanel]:
        with self._panels_lock:
            return list(self._panels.values())

    def refresh_holders(self) -> None:
        for p in self.panels():
            try:
                p.refresh(self.row, self.snap.text(), {}, self._link())
            except Exception:
                pass

    # -- to the controller --------------------------------------------------------------
    def command(self, client_id: int, name: str) -> dict[str, Any]:
        """Send a command for a browser, if it holds control."""
        ok, why = self.lock.may_command(client_id)
        if not ok:
            return {"ok": False, "applied": False, "refusal": why}
        try:
            return self.channel.command(name, source=f"panel:browser-{client_id}")
        except ChannelError as exc:
            return {"ok": False, "applied": False, "error": str(exc)}

    def tune(self, client_id: int, name: str, value: float) -> dict[str, Any]:
        ok, why = self.lock.may_command(client_id)
        if not ok:
            return {"ok": False, "applied": False, "refusal": why}
        try:
            return self.channel.request("tune", name=name, value=value,
                                        source=f"panel:browser-{client_id}")
        except ChannelError as exc:
            return {"ok": False, "applied": False, "error": str(exc)}

    def check(self, pose: Any) -> tuple[PoseCheck, list[str]]:
        """The preview of a target: its own check, and the way there from the command."""
        row = self.row
        with self._check_lock:
            chk = check_pose(self.crane, pose, self.payload_mass, self.payload_com,
                             self.clearance, self.clearance_m)
            path: list[str] = []
            if chk.ok and row is not None:
                start = np.asarray(row["pose_cmd"]).reshape(4, 4)
                path = check_path(self.crane, start, pose, self.payload_mass,
                                  self.payload_com, self.clearance, self.clearance_m)
        return chk, path

    def _link(self) -> str:
        age = self.snap.heartbeat_age_s
        if self.snap.closed:
            return "<span style='color:#b00020'>controller ended</span>"
        if not math.isfinite(age) or age > LINK_STALE_S:
            return f"<span style='color:#b00020'>lost (no snapshot for {age:.1f} s)</span>"
        return f"ok ({age * 1000:.0f} ms)"

    # -- the loop -------------------------------------------------------------------------
    def run(self) -> None:
        """Refresh every page until the controller ends (or :meth:`stop`)."""
        period = 1.0 / UPDATE_HZ
        next_scope = 0.0
        gone_since: float | None = None
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self._tick(t0 >= next_scope)
            except Exception as exc:  # a page that failed must not end the panel
                print(f"robocrane panel: {type(exc).__name__}: {exc}", file=sys.stderr)
            if t0 >= next_scope:
                next_scope = t0 + 1.0 / SCOPE_HZ
            # the controller closed its snapshot, or died without closing it (killed: the
            # panel, its child, is then another process's)
            if self.snap.closed or os.getppid() != self._parent:
                gone_since = gone_since or t0
                if t0 - gone_since > 2.0:
                    break
            time.sleep(max(0.0, period - (time.monotonic() - t0)))

    def _tick(self, scopes: bool) -> None:
        rows, n = self.snap.rows_since(self._rows_seen)
        self._rows_seen = n
        if len(rows):
            self.scopes.extend(rows)
            self.row = self.snap.layout.decode(rows[-1])
        row = self.row
        text = self.snap.text()
        stats = self.snap.timing_stats()
        link = self._link()
        ahead_lines: list[str] | None = None
        if row is not None:
            pose = np.asarray(row["pose_est"]).reshape(4, 4)
            cells = np.asarray(row["t_meas"])
            tens = cells if np.all(np.isfinite(cells)) else np.asarray(row["tensions_cmd"])
            self.scene.update(pose, tens)
            panels = self.panels()
            if any(p.ahead.value for p in panels):
                ahead = extrapolate(np.asarray(row["pose_cmd"]).reshape(4, 4),
                                    np.asarray(row["twist"]), 1.0)
                with self._check_lock:
                    chk = check_pose(self.crane, ahead, self.payload_mass, self.payload_com,
                                     self.clearance, self.clearance_m)
                ahead_lines = chk.problems
                self.scene.show_ahead(ahead, chk.tensions)
            else:
                self.scene.show_ahead(None)
        series = self.scopes.series() if scopes else {}
        for p in self.panels():
            p.refresh(row, text, stats, link)
            p.show_ahead(ahead_lines if p.ahead.value else None)
            if series:
                p.draw_scopes(series)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self._stop.set()
        try:
            with contextlib.redirect_stdout(sys.stderr):
                self.server.stop()
        finally:
            self.channel.close()


def _require_free_port(host: str, port: int) -> None:
    """Refuse a port another server holds (viser would move to the next free one, and
    the operator's browser, pointed at the port asked for, would reach that other server:
    a stale panel or another crane's).

    Raises:
        OSError: the port is in use.
    """
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET,
                       socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise OSError(f"port {port} on {host} is in use (another panel still "
                          f"running?): {exc.strerror or exc}") from None


def main(argv: list[str] | None = None) -> int:
    """``python -m robocrane.apps.panel --socket PATH [--host H] [--port N]``: the panel
    process (started by ``robocrane servo --panel`` and ``robocrane demo --panel``)."""
    p = argparse.ArgumentParser(prog="robocrane-panel", description=main.__doc__)
    p.add_argument("--socket", required=True)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8080)
    args = p.parse_args(argv)
    try:
        app = PanelApp(args.socket, args.host, args.port)
    except (ChannelError, OSError) as exc:
        print(f"robocrane panel: {exc}", file=sys.stderr)
        return 2
    print(f"robocrane panel: {app.url}", flush=True)
    try:
        app.run()
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
    return 0


__all__ = ["ClientPanel", "PanelApp", "main"]
