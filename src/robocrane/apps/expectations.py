"""The expectations of a scenario file (its ``[expect]`` table), one class each.

Each expectation reads its fields from the file (:meth:`Expectation.parse`, which
rejects what it does not know) and checks a run's trace against the simulated
crane's ground truth (:meth:`Expectation.check`, a list of one-line failures,
each starting with the dotted field it came from)::

    [expect]
    no_faults = true                 # no fault latched
    tensions_within_limits = true    # true tensions within [t_min, t_max] throughout
    final_mode = "stopped"
    min_margin_n = 100.0             # smallest margin at the commanded pose while moving

    [expect.final_pose]              # the plant's pose at the end
    xyzrpy = [0.2, 0.1, 3.2, 0.0, 0.0, 0.3]
    tol_m = 0.01
    tol_rad = 0.01                   # (optional)
    source = "plant"                 # or "estimate"

    [[expect.tracking]]              # commanded pose vs the plant over a window
    from_s = 0.5
    to_s = 2.0
    max_error_m = 0.005
    max_error_rad = 0.01             # (optional)

    [[expect.tool_point]]            # a tool frame's origin holds still (motion about it)
    tool = "pipe-flange"
    from_s = 0.4
    to_s = 2.0
    tol_m = 0.005

    [[expect.contact_force]]         # the force sensor at a time (or over a window)
    at_s = 6.0                       # or from_s / to_s
    value_n = 200.0                  # (default: the controller's force set-point)
    tol_pct = 2.0                    # or tol_n

    [expect.fault]                   # an injected fault is detected, fast
    kind = "drive-fault"             # a sim fault kind, or "stale-input" (an input dropout)
    within_s = 0.1                   # after the first injection (dropout) of that kind
    max_motion_after_m = 0.02        # (optional) how far the platform moves after detection
    max_tension_after_n = 8000.0     # (optional) the largest true tension after detection
    reason = "drive fault"           # (optional) a substring of the fault's reason

    [expect.golden]                  # a stored trace beside the scenario
    file = "NAME.golden.npz"
    tolerance = { pose = 1e-6, tensions = 0.5 }   # per channel (defaults: GOLDEN_TOLERANCES)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from robocrane.config import Table

GOLDEN_TOLERANCES: dict[str, float] = {
    "pose": 1e-6, "pose_estimate": 1e-6, "pose_cmd": 1e-6, "lengths_cmd": 1e-6,
    "lengths_meas": 1e-6, "tensions": 1e-2, "force_z": 1e-2, "min_margin_n": 1e-2,
    "step_fraction": 1e-9,
}
"""Channels of a golden trace and their default absolute tolerances [m, N, –]."""

FAULT_WORDS: dict[str, tuple[str, ...]] = {
    "drive-fault": ("drive fault",),
    "sensor-nan": ("not finite", "out of range", "nan"),
    "encoder-jump": ("encoder jump",),
    "encoder-stuck": ("stuck", "slip"),
    "cable-slack": ("slack", "broken"),
}
"""A fault class → words one of which the controller's fault reason contains."""
FAULT_KINDS = (*FAULT_WORDS, "stale-input")


@dataclass
class Context:
    """What a check sees: the trace, the crane, the scenario and its controller settings."""

    trace: Any
    crane: Any
    scenario: Any
    settings: Any
    update_golden: bool = False
    notes: list[str] = field(default_factory=list)


class Expectation:
    """One entry of ``[expect]``: ``key`` names it in the file."""

    key: ClassVar[str]
    many: ClassVar[bool] = False  # an array of tables ([[expect.key]])
    where: str = ""

    @classmethod
    def parse(cls, t: Table) -> Expectation:
        raise NotImplementedError

    def check(self, ctx: Context) -> list[str]:
        raise NotImplementedError


def _window(t: Table) -> tuple[float, float]:
    a = t.number("from_s", nonnegative=True)
    b = t.number("to_s", nonnegative=True)
    if b < a:
        raise t.fail("to_s", f"must not be before from_s ({a:g} s)")
    return float(a), float(b)


def _mask(tr: Any, a: float, b: float) -> np.ndarray:
    return (tr.t >= a - 1e-9) & (tr.t <= b + 1e-9)


def _rot_angle(r: np.ndarray) -> float:
    c = (np.trace(r) - 1.0) / 2.0
    return float(math.acos(max(-1.0, min(1.0, c))))


# -- the simple flags -------------------------------------------------------------------
@dataclass
class NoFaults(Expectation):
    key = "no_faults"
    wanted: bool = True

    def check(self, ctx: Context) -> list[str]:
        faults = sorted({f for f in ctx.trace.status.fault if f})
        if self.wanted and faults:
            return [f"{self.where}: expected no faults, got {faults}"]
        return []


@dataclass
class TensionsWithinLimits(Expectation):
    key = "tensions_within_limits"
    wanted: bool = True

    def check(self, ctx: Context) -> list[str]:
        tr, c = ctx.trace, ctx.crane.cables
        lo, hi = float(tr.tensions.min()), float(tr.tensions.max())
        if self.wanted and not (lo >= c.t_min_n and hi <= c.t_max_n):
            k = int(np.argmin(tr.tensions.min(axis=1))) if lo < c.t_min_n else \
                int(np.argmax(tr.tensions.max(axis=1)))
            return [f"{self.where}: a true tension left [{c.t_min_n:g}, {c.t_max_n:g}] N "
                    f"(range {lo:.1f}..{hi:.1f} N; worst at {tr.t[k]:.3f} s)"]
        return []


@dataclass
class FinalMode(Expectation):
    key = "final_mode"
    mode: str = ""

    def check(self, ctx: Context) -> list[str]:
        got = str(ctx.trace.mode[-1])
        return [] if got == self.mode else [
            f"{self.where}: expected final mode {self.mode!r}, got {got!r}"]


@dataclass
class MinMargin(Expectation):
    key = "min_margin_n"
    margin_n: float = 0.0

    def check(self, ctx: Context) -> list[str]:
        tr = ctx.trace
        moving = tr.mode != "off"
        got = float(tr.status.min_margin_n[moving].min()) if moving.any() else 0.0
        return [] if got >= self.margin_n else [
            f"{self.where}: smallest margin {got:.1f} N below {self.margin_n:g} N"]


# -- poses ------------------------------------------------------------------------------
@dataclass
class FinalPose(Expectation):
    key = "final_pose"
    xyzrpy: tuple[float, ...] = ()
    tol_m: float = 0.0
    tol_rad: float | None = None
    source: str = "plant"

    @classmethod
    def parse(cls, t: Table) -> FinalPose:
        return cls(tuple(float(x) for x in t.array("xyzrpy", (6,))),
                   t.number("tol_m", positive=True),
                   t.number("tol_rad", positive=True) if t.has("tol_rad") else None,
                   t.string("source", "plant", choices=("plant", "estimate")))

    def check(self, ctx: Context) -> list[str]:
        from robocrane.poses import pose_from_xyzrpy

        tr = ctx.trace
        pose = (tr.pose if self.source == "plant" else tr.pose_estimate)[-1]
        want = pose_from_xyzrpy(*self.xyzrpy)
        dp = float(np.linalg.norm(pose[:3, 3] - want[:3, 3]))
        out = []
        if dp > self.tol_m:
            out.append(f"{self.where}: final position {np.round(pose[:3, 3], 4).tolist()} is "
                       f"{dp * 1000:.2f} mm from the expected, tolerance {self.tol_m * 1000:g} mm")
        if self.tol_rad is not None:
            dr = _rot_angle(want[:3, :3].T @ pose[:3, :3])
            if dr > self.tol_rad:
                out.append(f"{self.where}: final attitude {dr:.4f} rad from the expected, "
                           f"tolerance {self.tol_rad:g} rad")
        return out


@dataclass
class Tracking(Expectation):
    key = "tracking"
    many = True
    window: tuple[float, float] = (0.0, 0.0)
    max_error_m: float = 0.0
    max_error_rad: float | None = None

    @classmethod
    def parse(cls, t: Table) -> Tracking:
        return cls(_window(t), t.number("max_error_m", positive=True),
                   t.number("max_error_rad", positive=True) if t.has("max_error_rad") else None)

    def check(self, ctx: Context) -> list[str]:
        tr = ctx.trace
        m = _mask(tr, *self.window)
        if not m.any():
            return [f"{self.where}: the window {self.window} s holds no cycle of the run"]
        err = np.linalg.norm(tr.pose_cmd[m, :3, 3] - tr.pose[m, :3, 3], axis=1)
        k = int(np.argmax(err))
        out = []
        if err[k] > self.max_error_m:
            out.append(f"{self.where}: tracking error {err[k] * 1000:.2f} mm at "
                       f"{tr.t[m][k]:.3f} s, limit {self.max_error_m * 1000:g} mm")
        if self.max_error_rad is not None:
            rel = np.einsum("nji,njk->nik", tr.pose_cmd[m, :3, :3], tr.pose[m, :3, :3])
            ang = np.array([_rot_angle(r) for r in rel])
            j = int(np.argmax(ang))
            if ang[j] > self.max_error_rad:
                out.append(f"{self.where}: attitude tracking error {ang[j]:.4f} rad at "
                           f"{tr.t[m][j]:.3f} s, limit {self.max_error_rad:g} rad")
        return out


@dataclass
class ToolPoint(Expectation):
    key = "tool_point"
    many = True
    tool: str = ""
    window: tuple[float, float] = (0.0, 0.0)
    tol_m: float = 0.0

    @classmethod
    def parse(cls, t: Table) -> ToolPoint:
        return cls(t.string("tool"), _window(t), t.number("tol_m", positive=True))

    def check(self, ctx: Context) -> list[str]:
        tr = ctx.trace
        if self.tool not in ctx.crane.tools:
            return [f"{self.where}.tool: the model has no tool {self.tool!r} "
                    f"(tools: {', '.join(sorted(ctx.crane.tools)) or 'none'})"]
        x = np.asarray(ctx.crane.tools[self.tool])
        m = _mask(tr, *self.window)
        if not m.any():
            return [f"{self.where}: the window {self.window} s holds no cycle of the run"]
        pts = (tr.pose[m] @ x)[:, :3, 3]
        drift = np.linalg.norm(pts - pts[0], axis=1)
        k = int(np.argmax(drift))
        moved = float(np.linalg.norm(tr.pose[m][-1, :3, 3] - tr.pose[m][0, :3, 3]))
        if drift[k] > self.tol_m:
            return [f"{self.where}: the {self.tool} point moved {drift[k] * 1000:.2f} mm "
                    f"(at {tr.t[m][k]:.3f} s; the platform origin moved {moved * 1000:.1f} mm), "
                    f"tolerance {self.tol_m * 1000:g} mm"]
        return []


# -- force ------------------------------------------------------------------------------
@dataclass
class ContactForce(Expectation):
    key = "contact_force"
    many = True
    window: tuple[float, float] = (0.0, 0.0)
    value_n: float | None = None
    tol_n: float | None = None
    tol_pct: float | None = None

    @classmethod
    def parse(cls, t: Table) -> ContactForce:
        if t.has("at_s"):
            a = t.number("at_s", nonnegative=True)
            win = (a, a)
        else:
            win = _window(t)
        tol_n = t.number("tol_n", positive=True) if t.has("tol_n") else None
        tol_pct = t.number("tol_pct", positive=True) if t.has("tol_pct") else None
        if (tol_n is None) == (tol_pct is None):
            raise t.fail("tol_pct", "give exactly one of tol_pct and tol_n")
        return cls(win, t.number("value_n") if t.has("value_n") else None, tol_n, tol_pct)

    def check(self, ctx: Context) -> list[str]:
        tr = ctx.trace
        value = ctx.settings.force_setpoint_n if self.value_n is None else self.value_n
        tol = self.tol_n if self.tol_n is not None else abs(value) * (self.tol_pct or 0) / 100
        a, b = self.window
        m = _mask(tr, a, b) if b > a else np.abs(tr.t - a) == np.abs(tr.t - a).min()
        if not m.any():
            return [f"{self.where}: the window {self.window} s holds no cycle of the run"]
        f = tr.force_z[m]
        k = int(np.argmax(np.abs(f - value)))
        if abs(f[k] - value) > tol:
            when = f"at {tr.t[m][k]:.3f} s"
            return [f"{self.where}: contact force {f[k]:.1f} N {when}, expected "
                    f"{value:g} ± {tol:.2f} N"]
        return []


# -- faults -----------------------------------------------------------------------------
@dataclass
class ExpectedFault(Expectation):
    key = "fault"
    kind: str = ""
    within_s: float = 0.0
    max_motion_after_m: float | None = None
    reason: str | None = None
    max_tension_after_n: float | None = None

    @classmethod
    def parse(cls, t: Table) -> ExpectedFault:
        return cls(t.string("kind", choices=FAULT_KINDS), t.number("within_s", positive=True),
                   t.number("max_motion_after_m", positive=True)
                   if t.has("max_motion_after_m") else None,
                   t.string("reason") if t.has("reason") else None,
                   t.number("max_tension_after_n", positive=True)
                   if t.has("max_tension_after_n") else None)

    def _injected_at(self, ctx: Context) -> float | None:
        for t, kind, value in ctx.scenario.events:
            if self.kind == "stale-input" and kind == "input" and value is None:
                return float(t)
            if kind == "fault" and str(value[0]) == self.kind:
                return float(t)
        return None

    def check(self, ctx: Context) -> list[str]:
        tr = ctx.trace
        t_inj = self._injected_at(ctx)
        if t_inj is None:
            what = "a dropout event" if self.kind == "stale-input" else \
                f"a fault = [{self.kind!r}, …] event"
            return [f"{self.where}.kind: the scenario injects no {self.kind} ({what})"]
        after = tr.t >= t_inj - 1e-9
        if self.kind == "stale-input":
            hit = after & tr.status.stale_input.astype(bool)
            what = "stale input"
        else:
            words = (self.reason.lower(),) if self.reason else FAULT_WORDS[self.kind]
            reasons = [f.lower() for f in tr.status.fault]
            hit = after & np.array([bool(r) and any(w in r for w in words) for r in reasons])
            what = f"a {self.kind} fault"
        idx = np.flatnonzero(hit)
        if not len(idx):
            other = sorted({f for f, a in zip(tr.status.fault, after, strict=True) if f and a})
            seen = f" (latched instead: {other[0]!r})" if other else " (no fault latched)"
            return [f"{self.where}: {what} injected at {t_inj:.3f} s was not detected"
                    f"{'' if self.kind == 'stale-input' else seen}"]
        k = int(idx[0])
        latency = float(tr.t[k] - t_inj)
        out = []
        if latency > self.within_s + 1e-9:
            out.append(f"{self.where}: {what} detected {latency * 1000:.0f} ms after the "
                       f"injection, limit {self.within_s * 1000:g} ms")
        if self.max_motion_after_m is not None:
            moved = float(np.linalg.norm(tr.pose[k:, :3, 3] - tr.pose[k, :3, 3], axis=1).max())
            if moved > self.max_motion_after_m:
                out.append(f"{self.where}: the platform moved {moved * 1000:.1f} mm after the "
                           f"detection at {tr.t[k]:.3f} s, limit "
                           f"{self.max_motion_after_m * 1000:g} mm")
        if self.max_tension_after_n is not None:
            worst = float(tr.tensions[k:].max())
            if worst > self.max_tension_after_n:
                out.append(f"{self.where}: a true tension reached {worst:.0f} N after the "
                           f"detection, limit {self.max_tension_after_n:g} N")
        return out


# -- golden trace -----------------------------------------------------------------------
def trace_channels(tr: Any) -> dict[str, np.ndarray]:
    """The arrays of a trace a golden file stores (``t`` and :data:`GOLDEN_TOLERANCES`)."""
    return {"t": tr.t, "pose": tr.pose, "pose_estimate": tr.pose_estimate,
            "pose_cmd": tr.pose_cmd, "lengths_cmd": tr.lengths_cmd,
            "lengths_meas": tr.lengths_meas, "tensions": tr.tensions, "force_z": tr.force_z,
            "min_margin_n": tr.status.min_margin_n, "step_fraction": tr.status.step_fraction}


@dataclass
class Golden(Expectation):
    key = "golden"
    file: str = ""
    tolerance: dict[str, float] = field(default_factory=dict)

    @classmethod
    def parse(cls, t: Table) -> Golden:
        file = t.string("file")
        tol = dict(GOLDEN_TOLERANCES)
        if t.has("tolerance"):
            tt = t.table("tolerance")
            for k in list(tt.data):
                if k not in GOLDEN_TOLERANCES:
                    raise tt.fail(k, f"not a golden channel (one of "
                                     f"{', '.join(GOLDEN_TOLERANCES)})")
                tol[k] = tt.number(k, nonnegative=True)
            tt.finish()
        return cls(file, tol)

    def path(self, scenario: Any) -> Path:
        p = Path(self.file)
        return p if p.is_absolute() else Path(scenario.source).parent / p

    def check(self, ctx: Context) -> list[str]:
        from robocrane import _io

        p = self.path(ctx.scenario)
        chans = trace_channels(ctx.trace)
        if ctx.update_golden:
            _io.save_npz(p, chans)
            ctx.notes.append(f"golden trace rewritten: {p} ({len(ctx.trace.t)} cycles, "
                             f"{len(chans) - 1} channels)")
            return []
        if not p.exists():
            return [f"{self.where}.file: {p} does not exist (write it with --update-golden)"]
        out = []
        with np.load(p, allow_pickle=False) as z:
            for name, tol in self.tolerance.items():
                if name not in z.files:
                    out.append(f"{self.where}: {p.name} has no channel {name!r} "
                               "(rewrite it with --update-golden)")
                    continue
                want, got = z[name], chans[name]
                if want.shape != got.shape:
                    out.append(f"{self.where}: {name} has shape {got.shape}, the golden trace "
                               f"{want.shape}")
                    continue
                d = np.abs(got - want).reshape(len(got), -1).max(axis=1) if got.size else got
                k = int(np.nanargmax(d)) if d.size else 0
                if d.size and (d[k] > tol or not np.isfinite(d[k])):
                    out.append(f"{self.where}.tolerance.{name}: differs from {p.name} by "
                               f"{d[k]:.3g} at {ctx.trace.t[k]:.3f} s, tolerance {tol:g}")
        return out


# -- the table --------------------------------------------------------------------------
KINDS: tuple[type[Expectation], ...] = (NoFaults, TensionsWithinLimits, FinalMode, MinMargin,
                                        FinalPose, Tracking, ToolPoint, ContactForce,
                                        ExpectedFault, Golden)
"""Every expectation a scenario file may hold."""


def parse_expectations(et: Table) -> list[Expectation]:
    """The ``[expect]`` table's entries (unknown keys are rejected)."""
    out: list[Expectation] = []
    for cls in KINDS:
        key = cls.key
        if not et.has(key):
            continue
        e: Expectation
        if cls is NoFaults:
            e = NoFaults(et.boolean(key))
        elif cls is TensionsWithinLimits:
            e = TensionsWithinLimits(et.boolean(key))
        elif cls is FinalMode:
            e = FinalMode(et.string(key))
        elif cls is MinMargin:
            e = MinMargin(et.number(key))
        elif cls.many:
            for t in et.tables(key):
                item = cls.parse(t)
                item.where = t.path
                t.finish()
                out.append(item)
            continue
        else:
            t = et.table(key)
            e = cls.parse(t)
            t.finish()
        e.where = et.field(key)
        out.append(e)
    return out


__all__ = ["FAULT_KINDS", "GOLDEN_TOLERANCES", "KINDS", "Context", "Expectation",
           "parse_expectations", "trace_channels"]
