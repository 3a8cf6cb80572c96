"""Clearance of platform, payload and cables from the model's obstacles (coal distances).

Each cycle the controller asks for the pairs that are close (a cheap bounding
test first) and gets, per pair, the distance ``d`` and its gradient along the
platform twist, ``ḋ = ∇d·ξ``, from the witness points: for a point ``w`` of the
moving body, ``ḋ = n·(v + ω × (w − p))`` with ``n`` the unit normal from the
obstacle towards the body; for a cable, whose exit point is fixed, the witness
at fraction ``s`` of the way from the exit point to the attachment point moves
with ``s`` times the attachment point's velocity.

Bodies: the platform as a thin triangular slab (its bounding box in {P}), the
payload as a box around its centre of mass (when carried), each cable as a
thin capsule. The obstacle the platform's force sensor is meant to touch is
not exempt: force mode lowers the clearance it asks for (``d_safe``) instead.

:meth:`ClearanceModel.close_pairs` evaluates every close pair at once (one coal
distance each, 5–10 µs plus its witness points). The control cycle uses
:meth:`ClearanceModel.track` instead, which spreads that work over
``every`` cycles: it keeps a table of all body–obstacle pairs, predicts each
pair's distance from its gradient between exact evaluations, and evaluates
exactly only ``1/every`` of the close pairs per cycle, the longest
unevaluated first — so each pair is refreshed about every ``every`` cycles, as
if all were evaluated together every ``every`` cycles, without one cycle in
``every`` paying for all of them. A pair that comes within the horizon is
evaluated at once when it could reach the clearance before its turn. And a
pair whose body cannot come close enough to matter before its next evaluation
*rests* — it is neither evaluated nor handed to the QP (and when its rest ends,
only its next evaluation puts it back into the QP): with ``r`` the most a
body can approach per cycle at the model's platform speed limits (twice over),
a pair last found at exact distance ``d`` rests while ``d − r·(age + 2·every)``
is above ``d_safe + r/γ``, where the QP's velocity damper (``dt·ḋ ≥ γ·(d_safe −
d)``) cannot bind (the ``2·every`` cycles cover its wait for an evaluation once
it is due). Above the work table most pairs rest; the table's pairs are
refreshed every ``every`` cycles only when the platform comes close. When a
cycle passes without a call (an idle or stiffness-mode cycle), the table starts
afresh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
from numpy.typing import NDArray

from robocrane._jit import entry_point, exact_array
from robocrane.control.clearance.kernels import (
    PAIR_ACTIVE,
    PAIR_AGE,
    PAIR_CANDIDATE,
    PAIR_VALID,
    broad_phase,
    clearance_advance,
    clearance_discover,
    clearance_frames,
    clearance_gather,
    clearance_gradient,
    crane_box_gap,
)
from robocrane.crane import Crane

FloatArray = NDArray[np.float64]

CABLE_RADIUS_M = 0.01
"""Capsule radius used for the cables (a 10 mm rope plus margin is ~2× this)."""
CABLE_SPHERES = 6
"""Bounding spheres per cable in the broad phase."""


@dataclass
class _Body:
    name: str
    geometry: coal.CollisionGeometry
    kind: int  # 0 platform-fixed, 1 cable
    local: FloatArray  # platform-fixed: centre in {P}; cable: index in [0]
    radius: float  # bounding-sphere radius [m]


class _PairTable:
    """Distance, gradient and bookkeeping of every body–obstacle pair (allocated once)."""

    def __init__(self, n_pairs: int) -> None:
        self.dist = np.full(n_pairs, np.inf)  # predicted since the last exact value
        self.exact = np.full(n_pairs, np.inf)  # the last exact value
        self.grad = np.zeros((n_pairs, 6))
        self.gap = np.full(n_pairs, np.inf)
        self.state = np.zeros((n_pairs, 4), dtype=np.int64)  # PAIR_* columns
        self.pick = np.zeros(n_pairs, dtype=np.int64)
        self.which = np.zeros(n_pairs, dtype=np.int64)
        self.n_candidates = 0
        self.credit = np.zeros(1, dtype=np.int64)  # evaluations owed, in 1/every
        self.next_cycle = -1  # the cycle expected next (another one: start afresh)
        self.next_discovery = 0


class ClearanceModel:
    """Distances and twist gradients of the close body–obstacle pairs.

    Args:
        crane: the model (obstacles, platform points, payload, force sensor).
        payload_half_extents: half sizes of the payload's box [m] (None = no payload body).
        payload_center: payload box centre in {P} [m].
        horizon_m: pairs farther apart than this (bounding spheres) are skipped.
        every: :meth:`track` refreshes each close pair about every this many cycles.
        period_s: the control period [s] (with the model's platform speed limits it
            bounds how far a body moves before its pair's turn comes).
    """

    def __init__(self, crane: Crane, payload_half_extents: FloatArray | None = None,
                 payload_center: FloatArray | None = None, horizon_m: float = 0.5, *,
                 every: int = 1, period_s: float = 0.001) -> None:
        if every < 1 or not period_s > 0.0:
            raise ValueError(f"every must be >= 1 and period_s > 0, got {every}, {period_s}")
        self.crane = crane
        self.horizon_m = float(horizon_m)
        self.every = int(every)
        self.period_s = float(period_s)
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()
        self.obstacles: list[tuple[str, coal.CollisionGeometry, FloatArray, FloatArray, float]] = []
        for o in crane.obstacles:
            if o.shape == "box":
                geom: coal.CollisionGeometry = coal.Box(*(2.0 * o.half_extents_m))
            else:
                geom = coal.Cylinder(float(o.half_extents_m[0]), 2.0 * float(o.half_extents_m[2]))
            radius = float(np.linalg.norm(o.half_extents_m))
            self.obstacles.append((o.name, geom, np.array(o.pose[:3, :3]),
                                   np.array(o.pose[:3, 3]), radius))
        self._obs_pos = np.array([o[3] for o in self.obstacles]).reshape(-1, 3)
        self._obs_radius = np.array([o[4] for o in self.obstacles])
        pts = crane.platform_points
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        if crane.force_sensor is not None:  # the plate under the platform belongs to it
            fs = crane.force_sensor
            plate = fs.position_m
            reach = np.array([fs.plate_half_size_m, fs.plate_half_size_m, 0.0])
            lo = np.minimum(lo, plate - reach)
            hi = np.maximum(hi, plate + reach)
        half = np.maximum((hi - lo) / 2.0, 0.02)
        self.bodies: list[_Body] = [
            _Body("platform", coal.Box(*(2.0 * half)), 0, (hi + lo) / 2.0,
                  float(np.linalg.norm(half)))
        ]
        if payload_half_extents is not None:
            ph = np.asarray(payload_half_extents, dtype=np.float64)
            pc = np.zeros(3) if payload_center is None else np.asarray(payload_center, float)
            self.bodies.append(_Body("payload", coal.Box(*(2.0 * ph)), 0, pc,
                                     float(np.linalg.norm(ph))))
        for i in range(6):
            self.bodies.append(_Body(f"cable {i + 1}", coal.Capsule(CABLE_RADIUS_M, 1.0), 1,
                                     np.array([float(i)]), 0.0))
        self._n_fixed = sum(1 for b in self.bodies if b.kind == 0)
        # world-aligned bounding boxes of the obstacles, and how far platform-fixed
        # bodies reach from the platform origin
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        boxes = [o.pose[:3, 3] + (corners * o.half_extents_m) @ o.pose[:3, :3].T
                 for o in crane.obstacles]
        self._obs_lo = np.array([b.min(axis=0) for b in boxes]).reshape(-1, 3)
        self._obs_hi = np.array([b.max(axis=0) for b in boxes]).reshape(-1, 3)
        self._platform_reach = max(float(np.linalg.norm(b.local)) + b.radius
                                   for b in self.bodies[: self._n_fixed])
        self._cable_frac = (np.arange(CABLE_SPHERES) + 0.5) / CABLE_SPHERES
        self._obs_rot = np.array([o.pose[:3, :3] for o in crane.obstacles]).reshape(-1, 3, 3)
        self._obs_half = np.array([o.half_extents_m for o in crane.obstacles]).reshape(-1, 3)
        self._fixed_local = np.array([b.local for b in self.bodies[: self._n_fixed]])
        self._fixed_radius = np.array([b.radius for b in self.bodies[: self._n_fixed]])
        self._body_gap = np.empty((len(self.bodies), len(self.obstacles)))
        # the obstacles' placements are fixed: one coal transform each, set once; one
        # per body, set once per evaluation for the bodies the broad phase keeps
        self._obs_tf = []
        for _name, _geom, o_rot, o_pos, _r in self.obstacles:
            tf = coal.Transform3s()
            tf.setRotation(o_rot)
            tf.setTranslation(o_pos)
            self._obs_tf.append(tf)
        self._body_tf = [coal.Transform3s() for _ in self.bodies]
        # the compiled placements' outputs and the pairs' results, allocated once
        n_pairs = len(self.bodies) * max(1, len(self.obstacles))
        self._attach = np.empty((6, 3))
        self._seg_len = np.empty(6)
        self._fixed_pos = np.empty((self._n_fixed, 3))
        self._cable_rot = np.empty((6, 3, 3))
        self._cable_pos = np.empty((6, 3))
        self._rot = np.empty((3, 3))  # the pose's rotation (clearance_frames)
        self._placed = np.zeros(len(self.bodies), dtype=bool)
        self._nan3 = np.full(3, np.nan)
        # per-body views of the placements, taken once (a view costs as much as a
        # coal call's argument conversion)
        self._fixed_pos_v = list(self._fixed_pos)
        self._cable_rot_v = list(self._cable_rot)
        self._cable_pos_v = list(self._cable_pos)
        self._all = _PairTable(n_pairs)  # close_pairs' (every pair at once)
        self._tracked = _PairTable(n_pairs)  # track's (spread over cycles)
        # a pair that enters the horizon waits for its turn only if its body cannot
        # close the bounding gap down to the clearance before then: twice the reach of
        # ``every`` cycles at the model's platform speed limits
        lim = crane.limits
        speed = (math.inf if lim is None else
                 lim.platform_speed_m_s + lim.platform_angular_speed_rad_s * self._platform_reach)
        self.reach_m = 2.0 * self.period_s * speed
        """How far a body may come closer to an obstacle per cycle, twice over [m]."""
        self.defer_margin_m = 2 * self.every * self.reach_m
        """What a pair's body may close while it waits for its evaluation (up to about
        twice ``every`` cycles when several are due at once) [m]."""
        # track's two kernels through their compiled entry points (no type dispatch of
        # thirteen arguments every cycle): the table's arrays always have these types;
        # the caller's twist and row arrays are checked once, then known by identity
        t = self._tracked
        self._advance = entry_point(clearance_advance, t.dist, t.exact, t.grad, t.gap,
                                    t.state, np.zeros(6), self.period_s, self.every,
                                    self.reach_m, 0.0, 0.0, t.pick, t.credit)
        self._gather = entry_point(clearance_gather, t.dist, t.grad, t.state, self.horizon_m,
                                   np.zeros((1, 6)), np.zeros(1), t.which)
        self._xi_seen: object = None
        self._rows_seen: tuple[object, object] = (None, None)

    def close_pairs(self, pose: FloatArray, grad_out: FloatArray, dist_out: FloatArray,
                    names_out: list[str] | None = None) -> int:
        """Fill up to ``len(dist_out)`` rows with (∇d, d) of the closest pairs at ``pose``,
        every close pair evaluated now; returns the count.

        Pairs are taken closest first when there are more than rows.
        """
        if not self.obstacles:
            return 0
        t = self._all
        t.state.fill(0)
        t.n_candidates = 0
        t.n_candidates = self._discover(pose, t)
        if t.n_candidates:
            self._place(pose)
            state = t.state
            for p in range(len(t.dist)):
                if state[p, PAIR_CANDIDATE]:
                    self._evaluate(t, p, pose, math.inf)
        k = int(clearance_gather(t.dist, t.grad, t.state, self.horizon_m, grad_out, dist_out,
                                 t.which))
        if names_out is not None:
            names_out.extend(self.pair_name(int(p)) for p in t.which[:k])
        return k

    def track(self, pose: FloatArray, xi: FloatArray, cycle: int, grad_out: FloatArray,
              dist_out: FloatArray, d_safe: float, damper_gain: float) -> int:
        """The control cycle's :meth:`close_pairs`: the same rows, with the exact
        evaluations spread over :attr:`every` cycles (see the module docstring).

        Args:
            pose: the commanded pose of this cycle.
            xi: the last cycle's platform twist (the predictions move along it).
            cycle: the cycle's number; when it is not the one after the last call's,
                the table starts afresh (every close pair evaluated now).
            grad_out, dist_out: the rows, as for :meth:`close_pairs`.
            d_safe: the clearance the QP keeps this cycle [m].
            damper_gain: the QP's velocity-damper gain γ (the share of the distance
                to ``d_safe`` a cycle may close).

        Only the pairs whose distance could matter this cycle fill rows: one whose
        body cannot come within ``d_safe + reach/γ`` of its obstacle before its next
        evaluation rests (see :func:`~robocrane.control.clearance.kernels.clearance_advance`).
        """
        if not self.obstacles:
            return 0
        t = self._tracked
        fresh = cycle != t.next_cycle
        if fresh or cycle >= t.next_discovery:
            if fresh:  # a gap: nothing predicted can be trusted
                t.state.fill(0)
                t.credit[0] = 0
                t.n_candidates = 0
            t.n_candidates = self._discover(pose, t)
            t.next_discovery = cycle + self.every
        t.next_cycle = cycle + 1
        if t.n_candidates == 0:
            return 0
        # distances above the band cannot make the QP's velocity damper bind in one
        # cycle (γ·(d − d_safe) exceeds any approach), so pairs above it may rest
        band = float(d_safe + self.reach_m / damper_gain)
        rest_above = band + self.defer_margin_m
        urgent = math.inf if fresh else rest_above
        advance = self._advance if xi is self._xi_seen else self._checked_twist(xi)
        n = advance(t.dist, t.exact, t.grad, t.gap, t.state, xi, self.period_s, self.every,
                    self.reach_m, rest_above, urgent, t.pick, t.credit)
        if n:
            self._place(pose)
            pick = t.pick
            for i in range(n):
                self._evaluate(t, int(pick[i]), pose, rest_above)
        seen = self._rows_seen
        gather = (self._gather if grad_out is seen[0] and dist_out is seen[1]
                  else self._checked_rows(grad_out, dist_out))
        return int(gather(t.dist, t.grad, t.state, self.horizon_m, grad_out, dist_out,
                          t.which))

    def _checked_twist(self, xi: FloatArray) -> Any:
        """``clearance_advance``'s entry point when ``xi`` has its exact type (then kept
        and known by identity), else the dispatching kernel."""
        if exact_array(xi, np.float64, (6,)):
            self._xi_seen = xi
            return self._advance
        return clearance_advance

    def _checked_rows(self, grad_out: FloatArray, dist_out: FloatArray) -> Any:
        """``clearance_gather``'s entry point for row arrays of its exact types (then
        kept and known by identity), else the dispatching kernel."""
        if (exact_array(grad_out, np.float64, (-1, 6))
                and exact_array(dist_out, np.float64, (len(grad_out),))):
            self._rows_seen = (grad_out, dist_out)
            return self._gather
        return clearance_gather

    def pair_name(self, p: int) -> str:
        """``"body / obstacle"`` of pair index ``p``."""
        bi, oi = divmod(p, len(self.obstacles))
        return f"{self.bodies[bi].name} / {self.obstacles[oi][0]}"

    # -- the pieces ----------------------------------------------------------------
    def _discover(self, pose: FloatArray, t: _PairTable) -> int:
        """The candidate pairs at ``pose`` into ``t``; returns their number."""
        body_gap = self._body_gap
        # cheapest test first: the crane's bounding box (exits, attachments, platform body)
        # against each obstacle's bounding box; most cycles end here
        if crane_box_gap(pose, self.crane.base_points, self.crane.platform_points,
                         self._platform_reach, self._obs_lo, self._obs_hi) > self.horizon_m:
            if t.n_candidates == 0:
                return 0  # (and none before: nothing to drop)
            body_gap.fill(math.inf)
        else:
            # broad phase (compiled): spheres covering each body (cables as CABLE_SPHERES
            # spheres each) against each obstacle's box (exact point-to-box distance)
            broad_phase(pose, self.crane.base_points, self.crane.platform_points,
                        self._fixed_local, self._fixed_radius, self._cable_frac,
                        self._obs_pos, self._obs_rot, self._obs_half, body_gap)
        return int(clearance_discover(body_gap, self.horizon_m, t.gap, t.state))

    def _place(self, pose: FloatArray) -> None:
        """Placements (compiled) at ``pose``: attachment points, cable lengths and frames,
        body centres; each body's coal transform is set when it is first needed."""
        clearance_frames(pose, self.crane.base_points, self.crane.platform_points,
                         self._fixed_local, self._attach, self._seg_len, self._fixed_pos,
                         self._cable_rot, self._cable_pos, self._rot)
        self._placed.fill(False)

    def _evaluate(self, t: _PairTable, p: int, pose: FloatArray, rest_above: float) -> None:
        """Pair ``p``'s exact distance and gradient at ``pose`` (after :meth:`_place`); it
        is active (fills a row until its next evaluation) unless the distance is above
        ``rest_above`` or the horizon."""
        bi, oi = divmod(p, len(self.obstacles))
        body = self.bodies[bi]
        cable = bi - self._n_fixed
        tf = self._body_tf[bi]
        state = t.state
        state[p, PAIR_VALID] = 1
        state[p, PAIR_AGE] = 0
        if not self._placed[bi]:  # place each body once
            if cable < 0:
                tf.setRotation(self._rot)
                tf.setTranslation(self._fixed_pos_v[bi])
            else:
                length = float(self._seg_len[cable])
                if length == 0.0:
                    t.dist[p] = t.exact[p] = math.inf  # degenerate cable: no distance
                    state[p, PAIR_ACTIVE] = 0
                    return
                body.geometry.halfLength = length / 2.0
                tf.setRotation(self._cable_rot_v[cable])
                tf.setTranslation(self._cable_pos_v[cable])
            self._placed[bi] = True
        res = self._res
        res.clear()
        d = coal.distance(self.obstacles[oi][1], self._obs_tf[oi], body.geometry, tf,
                          self._req, res)
        t.dist[p] = d
        t.exact[p] = d
        state[p, PAIR_ACTIVE] = 0 if d > rest_above else 1
        if d > self.horizon_m:  # dropped by the gather (and resting)
            t.grad[p] = 0.0
            return
        w_obs = res.getNearestPoint1()
        w_body = res.getNearestPoint2()
        exits = self.crane.base_points
        if not clearance_gradient(w_obs, w_body, self._nan3, d, cable, pose, self._attach, exits,
                                  t.grad, p):
            clearance_gradient(w_obs, w_body, np.asarray(res.normal, dtype=np.float64), d,
                               cable, pose, self._attach, exits, t.grad, p)
