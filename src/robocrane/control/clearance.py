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
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
from numpy.typing import NDArray

from robocrane.control.kernels import (
    broad_phase,
    clearance_frames,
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


class ClearanceModel:
    """Distances and twist gradients of the close body–obstacle pairs.

    Args:
        crane: the model (obstacles, platform points, payload, force sensor).
        payload_half_extents: half sizes of the payload's box [m] (None = no payload body).
        payload_center: payload box centre in {P} [m].
        horizon_m: pairs farther apart than this (bounding spheres) are skipped.
    """

    def __init__(self, crane: Crane, payload_half_extents: FloatArray | None = None,
                 payload_center: FloatArray | None = None, horizon_m: float = 0.5) -> None:
        self.crane = crane
        self.horizon_m = float(horizon_m)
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
        self._rot_tmp = np.empty((3, 3))
        self._placed = np.zeros(len(self.bodies), dtype=bool)
        self._pair_d = np.empty(n_pairs)
        self._pair_grad = np.empty((n_pairs, 6))
        self._nan3 = np.full(3, np.nan)

    def close_pairs(self, pose: FloatArray, grad_out: FloatArray, dist_out: FloatArray,
                    names_out: list[str] | None = None) -> int:
        """Fill up to ``len(dist_out)`` rows with (∇d, d) of the closest pairs; returns the count.

        Pairs are taken closest first when there are more than rows.
        """
        rot = pose[:3, :3]
        n_obs = len(self.obstacles)
        if n_obs == 0:
            return 0
        # cheapest test first: the crane's bounding box (exits, attachments, platform body)
        # against each obstacle's bounding box; most cycles end here
        if crane_box_gap(pose, self.crane.base_points, self.crane.platform_points,
                         self._platform_reach, self._obs_lo, self._obs_hi) > self.horizon_m:
            return 0
        # broad phase (compiled): spheres covering each body (cables as CABLE_SPHERES
        # spheres each) against each obstacle's box (exact point-to-box distance)
        body_gap = self._body_gap
        if broad_phase(pose, self.crane.base_points, self.crane.platform_points,
                       self._fixed_local, self._fixed_radius, self._cable_frac,
                       self._obs_pos, self._obs_rot, self._obs_half, body_gap) > self.horizon_m:
            return 0
        # placements (compiled): attachment points, cable lengths and frames, body centres
        attach, seg_len, fixed_pos = self._attach, self._seg_len, self._fixed_pos
        cable_rot, cable_pos = self._cable_rot, self._cable_pos
        exits = self.crane.base_points
        clearance_frames(pose, exits, self.crane.platform_points, self._fixed_local, attach,
                         seg_len, fixed_pos, cable_rot, cable_pos)
        n_fixed = self._n_fixed
        placed = self._placed
        placed[:] = False
        res, req, horizon = self._res, self._req, self.horizon_m
        bodies, obstacles = self.bodies, self.obstacles
        dists = self._pair_d
        grads = self._pair_grad
        which: list[tuple[int, int]] = []
        for bi, oi in zip(*np.nonzero(body_gap <= horizon), strict=True):
            bi, oi = int(bi), int(oi)
            body = bodies[bi]
            cable = bi - n_fixed
            tf = self._body_tf[bi]
            if not placed[bi]:  # place each body once
                if cable < 0:
                    self._rot_tmp[...] = rot
                    tf.setRotation(self._rot_tmp)
                    tf.setTranslation(fixed_pos[bi])
                else:
                    if seg_len[cable] == 0.0:
                        continue  # degenerate cable: no distance
                    body.geometry.halfLength = float(seg_len[cable]) / 2.0
                    tf.setRotation(cable_rot[cable])
                    tf.setTranslation(cable_pos[cable])
                placed[bi] = True
            res.clear()
            d = coal.distance(obstacles[oi][1], self._obs_tf[oi], body.geometry, tf, req, res)
            if d > horizon:
                continue
            j = len(which)
            w_obs = res.getNearestPoint1()
            w_body = res.getNearestPoint2()
            if not clearance_gradient(w_obs, w_body, self._nan3, cable, pose, attach, exits,
                                      grads[j]):
                clearance_gradient(w_obs, w_body, np.asarray(res.normal, dtype=np.float64),
                                   cable, pose, attach, exits, grads[j])
            dists[j] = d
            which.append((bi, oi))
        order = np.argsort(dists[: len(which)], kind="stable")
        k = min(len(which), len(dist_out))
        for i in range(k):
            j = int(order[i])
            dist_out[i] = dists[j]
            grad_out[i] = grads[j]
            if names_out is not None:
                bi, oi = which[j]
                names_out.append(f"{bodies[bi].name} / {obstacles[oi][0]}")
        return k
