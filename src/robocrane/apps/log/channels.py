"""The session log's channels: one table, one message builder per channel.

=========================  ===================  =========  ==============================
topic                      schema               rate       what
=========================  ===================  =========  ==============================
/operator/input            robocrane.Operator…  cycle      the device's reading (raw where
                                                           the device has one, its
                                                           normalised axes, buttons,
                                                           packet time, stale) and the
                                                           axes the controller used
/operator/command          robocrane.Command    event      commands from the panel, the
                                                           servo loop, scripts
/controller/status         robocrane.StepStatus cycle      ``StepStatus.as_dict()``
/controller/mode           robocrane.ModeChange event      mode, frame, rate changes
/controller/faults         robocrane.Fault      event      a fault latched or cleared
/controller/timing         robocrane.Timing     cycle      the cycle's total, its wall
                                                           clock start, the logger's
                                                           own cost (stage times are
                                                           on the status)
/crane/encoders            robocrane.Encoders   cycle      raw and continuous counts
/crane/lengths             robocrane.Lengths    cycle      measured, set-point, target
/crane/tensions            robocrane.Tensions   cycle      load cells, model (static at
                                                           the commanded pose, exact at
                                                           the checked pose), true (sim)
/crane/contact_force       robocrane.Force      cycle      the force sensor's Fz
/crane/pose_estimate       robocrane.Pose       cycle      the controller's estimate
/crane/pose_command        robocrane.Pose       cycle      the verified commanded pose
/sim/pose_true             robocrane.Pose       cycle      the plant's pose (simulation)
/sim/events                robocrane.SimEvent   event      faults injected, wrenches
/tf                        foxglove.FrameTr…    10 cycles  world→base (Z up→down),
                                                           base→platform(_true)
/scene                     foxglove.SceneUpdate 50 cycles  cables coloured by tension,
                                                           platform, exit points,
                                                           obstacles
/log/stats                 robocrane.LogStats   1000 cyc.  rows, dropped rows and events
=========================  ===================  =========  ==============================

Each builder takes the decoded row (:meth:`~robocrane.apps.log.layout.Layout.decode`)
and returns a JSON-ready dict; the schema of robocrane's channels is inferred from
the first message (:func:`~robocrane.apps.log.schemas.infer_schema`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

TF_EVERY = 10
SCENE_EVERY = 50
STATS_EVERY = 1000

JSON = dict[str, Any]


@dataclass(frozen=True)
class Channel:
    topic: str
    schema: str
    every: int  # 1: each cycle; N: each N-th cycle; 0: events
    sim_only: bool = False
    description: str = ""


CHANNELS: tuple[Channel, ...] = (
    Channel("/operator/input", "robocrane.OperatorInput", 1,
            description="the operator device's reading and the axes the controller used"),
    Channel("/operator/command", "robocrane.Command", 0, description="commands applied"),
    Channel("/controller/status", "robocrane.StepStatus", 1,
            description="StepStatus.as_dict() of every cycle"),
    Channel("/controller/mode", "robocrane.ModeChange", 0, description="mode/frame changes"),
    Channel("/controller/faults", "robocrane.Fault", 0, description="faults latched, cleared"),
    Channel("/controller/timing", "robocrane.Timing", 1, description="cycle timing [us]"),
    Channel("/crane/encoders", "robocrane.Encoders", 1, description="encoder counts"),
    Channel("/crane/lengths", "robocrane.Lengths", 1, description="cable lengths [m]"),
    Channel("/crane/tensions", "robocrane.Tensions", 1, description="cable tensions [N]"),
    Channel("/crane/contact_force", "robocrane.ContactForce", 1, description="Fz [N]"),
    Channel("/crane/pose_estimate", "robocrane.Pose", 1, description="estimated T_BP"),
    Channel("/crane/pose_command", "robocrane.Pose", 1, description="commanded T_BP"),
    Channel("/sim/pose_true", "robocrane.Pose", 1, sim_only=True,
            description="the simulated plant's T_BP"),
    Channel("/sim/events", "robocrane.SimEvent", 0, sim_only=True,
            description="faults injected into and wrenches applied to the simulated crane"),
    Channel("/tf", "foxglove.FrameTransform", TF_EVERY, description="frame transforms"),
    Channel("/scene", "foxglove.SceneUpdate", SCENE_EVERY, description="3-D scene"),
    Channel("/log/stats", "robocrane.LogStats", STATS_EVERY, description="logger counts"),
)
"""Every channel of a session log."""

CYCLE_TOPICS = tuple(c.topic for c in CHANNELS if c.every == 1)


# -- helpers --------------------------------------------------------------------------------
def floats(a: Any) -> list[Any]:
    """A float array as a JSON list, non-finite values as null."""
    arr = np.asarray(a, dtype=np.float64)
    if np.isfinite(arr).all():
        return list(arr.tolist())
    return [float(x) if math.isfinite(x) else None for x in arr.ravel().tolist()]


def quaternion_xyzw(r: np.ndarray) -> list[float]:
    """A rotation matrix's unit quaternion ``(x, y, z, w)`` (w ≥ 0)."""
    m = r
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, \
            (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, \
            (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, \
            (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, \
            (m[1, 2] + m[2, 1]) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return [float(x), float(y), float(z), float(w)]


def xyzrpy(pose: np.ndarray) -> list[float]:
    """``(x, y, z, φx, φy, φz)`` with R = Rz·Ry·Rx (DESIGN §3)."""
    r = pose[:3, :3]
    ry = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    rx = math.atan2(r[2, 1], r[2, 2])
    rz = math.atan2(r[1, 0], r[0, 0])
    return [float(pose[0, 3]), float(pose[1, 3]), float(pose[2, 3]), rx, ry, rz]


def pose_message(cycle: int, t_s: float, matrix: np.ndarray) -> JSON:
    pose = matrix.reshape(4, 4)
    return {"cycle": cycle, "t_s": t_s, "position_m": pose[:3, 3].tolist(),
            "quaternion_xyzw": quaternion_xyzw(pose[:3, :3]), "xyzrpy": xyzrpy(pose)}


def pose_from_message(position: Any, quaternion_xyzw: Any) -> np.ndarray:
    """The 4×4 pose of a pose message (position, unit quaternion x, y, z, w)."""
    x, y, z, w = (float(v) for v in quaternion_xyzw)
    out = np.eye(4)
    out[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                   [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                   [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    out[:3, 3] = [float(v) for v in position]
    return out


def as_logged(pose: np.ndarray) -> np.ndarray:
    """``pose`` as a log stores it (through its quaternion), for exact comparisons."""
    return pose_from_message(pose[:3, 3], quaternion_xyzw(pose[:3, :3]))


def stamp(log_ns: int) -> JSON:
    return {"sec": log_ns // 1_000_000_000, "nsec": log_ns % 1_000_000_000}


def _vec(p: Any) -> JSON:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


IDENTITY_POSE: JSON = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                       "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def frame_transform(log_ns: int, parent: str, child: str, pose: np.ndarray) -> JSON:
    q = quaternion_xyzw(pose[:3, :3])
    return {"timestamp": stamp(log_ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": _vec(pose[:3, 3]),
            "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}


WORLD_TO_BASE = np.diag([1.0, -1.0, -1.0, 1.0])
"""{B} in a Z-up world frame: the crane's base frame has Z down (DESIGN §3)."""


def tension_colour(t: float | None, t_min: float, t_max: float) -> JSON:
    """Blue at t_min, green mid-range, red at t_max; magenta outside the limits."""
    if t is None or not math.isfinite(t):
        return {"r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0}
    if t < t_min or t > t_max:
        return {"r": 1.0, "g": 0.0, "b": 1.0, "a": 1.0}
    u = (t - t_min) / max(t_max - t_min, 1e-9)
    return {"r": min(1.0, 2 * u), "g": 1.0 - abs(2 * u - 1.0), "b": max(0.0, 1 - 2 * u),
            "a": 1.0}


def scene_update(log_ns: int, geometry: JSON, pose_est: np.ndarray, tensions: Any,
                 pose_true: np.ndarray | None, mode: str, first: bool) -> JSON:
    """The 3-D scene in {B}: cables (colour by tension), the platform, exit points, the
    plant's platform in simulation, obstacles (first update only; they do not move)."""
    a = np.asarray(geometry["base_points"])
    b = np.asarray(geometry["platform_points"])
    t_min, t_max = geometry["t_min_n"], geometry["t_max_n"]
    world_b = pose_est[:3, :3] @ b.T + pose_est[:3, 3:4]
    pts: list[JSON] = []
    cols: list[JSON] = []
    for i in range(6):
        pts += [_vec(a[i]), _vec(world_b[:, i])]
        c = tension_colour(None if tensions[i] is None else float(tensions[i]), t_min, t_max)
        cols += [c, c]
    ts = stamp(log_ns)
    life = {"sec": 0, "nsec": 0}

    def entity(eid: str, **prims: Any) -> JSON:
        e: JSON = {"timestamp": ts, "frame_id": "base", "id": eid, "lifetime": life,
                   "frame_locked": False, "metadata": [{"key": "mode", "value": mode}]}
        e.update(prims)
        return e

    def loop(points: np.ndarray, colour: JSON, thick: float) -> JSON:
        return {"type": 1, "pose": IDENTITY_POSE, "thickness": thick, "scale_invariant": True,
                "points": [_vec(p) for p in points.T], "color": colour, "colors": [],
                "indices": []}

    ents = [
        entity("cables", lines=[{"type": 2, "pose": IDENTITY_POSE, "thickness": 3.0,
                                 "scale_invariant": True, "points": pts,
                                 "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
                                 "colors": cols, "indices": []}]),
        entity("platform", lines=[loop(world_b, {"r": 1.0, "g": 0.8, "b": 0.1, "a": 1.0}, 5.0)],
               texts=[{"pose": {"position": _vec(pose_est[:3, 3]),
                                "orientation": IDENTITY_POSE["orientation"]},
                       "billboard": True, "font_size": 14.0, "scale_invariant": True,
                       "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": mode}]),
    ]
    if pose_true is not None:
        wt = pose_true[:3, :3] @ b.T + pose_true[:3, 3:4]
        ents.append(entity("platform_true",
                           lines=[loop(wt, {"r": 0.3, "g": 0.9, "b": 1.0, "a": 0.6}, 2.0)]))
    if first:
        ents.append(entity("exit_points", spheres=[
            {"pose": {"position": _vec(p), "orientation": IDENTITY_POSE["orientation"]},
             "size": {"x": 0.08, "y": 0.08, "z": 0.08},
             "color": {"r": 0.8, "g": 0.8, "b": 0.8, "a": 1.0}} for p in a]))
        cubes, cyls = [], []
        for o in geometry.get("obstacles", []):
            op = np.asarray(o["pose"])
            he = o["half_extents_m"]
            q = quaternion_xyzw(op[:3, :3])
            pose = {"position": _vec(op[:3, 3]),
                    "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}
            colour = {"r": 0.6, "g": 0.4, "b": 0.3, "a": 0.7}
            if o["shape"] == "box":
                cubes.append({"pose": pose, "size": {"x": 2 * he[0], "y": 2 * he[1],
                                                     "z": 2 * he[2]}, "color": colour})
            else:
                cyls.append({"pose": pose, "size": {"x": 2 * he[0], "y": 2 * he[1],
                                                    "z": 2 * he[2]},
                             "bottom_scale": 1.0, "top_scale": 1.0, "color": colour})
        ents.append(entity("obstacles", cubes=cubes, cylinders=cyls))
    return {"deletions": [], "entities": ents}


# -- the per-cycle builders ---------------------------------------------------------------
def build_cycle(d: JSON, status: JSON, sim: bool) -> dict[str, JSON]:
    """The per-cycle messages of one decoded row ``d`` (``status``: its as_dict())."""
    c = d["cycle"]
    t = status["t_s"]
    mask = d["operator.buttons"]
    buttons = [i + 1 for i in range(52) if mask >> i & 1] if mask else []
    op: JSON = {"cycle": c, "t_s": t, "packet_t_s": _finite(d["operator.packet_t_s"]),
                "stale": bool(d["operator.stale"]), "axes": floats(d["operator.axes"]),
                "buttons": buttons,
                "normalised": floats(d["operator.normalised"]) if "operator.normalised" in d
                else None,
                "raw": floats(d["operator.raw"]) if "operator.raw" in d else None}
    out: dict[str, JSON] = {"/operator/input": op}
    out["/controller/status"] = dict(status, cycle=c)
    tt = status.get("timings_us") or {}
    out["/controller/timing"] = {"cycle": c, "t_s": t, "total_us": tt.get("total"),
                                 "wall_s": d["wall_s"], "log_cost_us": d["log_cost_s"] * 1e6}
    if "encoders.counts" in d:
        out["/crane/encoders"] = {"cycle": c, "t_s": t,
                                  "raw_counts": d["encoders.raw_counts"].tolist(),
                                  "counts": d["encoders.counts"].tolist()}
    out["/crane/lengths"] = {"cycle": c, "t_s": t, **{
        f"{k}_m": floats(d[f"lengths.{k}"]) for k in ("measured", "setpoint", "target")
        if f"lengths.{k}" in d}, "speed_measured_m_s": floats(d.get("lengths.speed_measured",
                                                                    np.zeros(6)))}
    ten: JSON = {"cycle": c, "t_s": t,
                 "load_cells_n": floats(d["tensions.load_cells"])
                 if "tensions.load_cells" in d else None,
                 "model_n": floats(d["tensions.model"]) if "tensions.model" in d else None,
                 "next_n": floats(d["tensions.next"]) if "tensions.next" in d else None}
    if sim:
        ten["true_n"] = floats(d["sim.tensions"])
    out["/crane/tensions"] = ten
    out["/crane/contact_force"] = {"cycle": c, "t_s": t, "force_z_n": status.get("force_z_n")}
    out["/crane/pose_estimate"] = pose_message(c, t, d["pose.estimate"])
    out["/crane/pose_command"] = pose_message(c, t, d["pose.command"])
    if sim:
        out["/sim/pose_true"] = pose_message(c, t, d["sim.pose"])
    return out


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


Builder = Callable[..., JSON]

__all__ = ["CHANNELS", "CYCLE_TOPICS", "Channel", "build_cycle", "frame_transform",
           "scene_update"]
