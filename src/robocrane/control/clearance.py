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

import math
from dataclasses import dataclass

import coal
import numpy as np
from numpy.typing import NDArray

from robocrane.control.kernels import broad_phase, crane_box_gap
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


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """3-vector cross product (numpy's np.cross costs tens of µs per call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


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
        self._tf_a = coal.Transform3s()
        self._tf_b = coal.Transform3s()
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
        self._query = np.empty((self._n_fixed, 3))
        self._cable_frac = (np.arange(CABLE_SPHERES) + 0.5) / CABLE_SPHERES
        self._obs_rot = np.array([o.pose[:3, :3] for o in crane.obstacles]).reshape(-1, 3, 3)
        self._obs_half = np.array([o.half_extents_m for o in crane.obstacles]).reshape(-1, 3)
        self._fixed_local = np.array([b.local for b in self.bodies[: self._n_fixed]])
        self._fixed_radius = np.array([b.radius for b in self.bodies[: self._n_fixed]])
        self._body_gap = np.empty((len(self.bodies), len(self.obstacles)))

    def close_pairs(self, pose: FloatArray, grad_out: FloatArray, dist_out: FloatArray,
                    names_out: list[str] | None = None) -> int:
        """Fill up to ``len(dist_out)`` rows with (∇d, d) of the closest pairs; returns the count.

        Pairs are taken closest first when there are more than rows.
        """
        rot = pose[:3, :3]
        p = pose[:3, 3]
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
        attach = p + self.crane.platform_points @ rot.T  # (6, 3)
        exits = self.crane.base_points
        n_fixed = self._n_fixed
        seg = attach - exits
        seg_len = np.sqrt((seg * seg).sum(axis=1))
        q = self._query
        for k in range(n_fixed):
            q[k] = p + rot @ self.bodies[k].local
        cand = np.argwhere(body_gap <= self.horizon_m)
        centres = q
        found: list[tuple[float, FloatArray, str]] = []
        for bi, oi in cand:
            body = self.bodies[bi]
            name, geom, o_rot, o_pos, _r = self.obstacles[oi]
            if body.kind == 0:
                b_rot = rot
                b_pos = centres[bi]
                cable = -1
            else:
                cable = int(body.local[0])
                length = float(seg_len[cable])
                if length < 1e-9:
                    continue
                z = seg[cable] / length
                helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
                xx = _cross(helper, z)
                xx /= math.sqrt(float(xx @ xx))
                b_rot = np.empty((3, 3))
                b_rot[:, 0] = xx
                b_rot[:, 1] = _cross(z, xx)
                b_rot[:, 2] = z
                b_pos = (attach[cable] + exits[cable]) / 2.0
                body.geometry.halfLength = length / 2.0
            self._tf_a.setRotation(o_rot)
            self._tf_a.setTranslation(o_pos)
            self._tf_b.setRotation(b_rot)
            self._tf_b.setTranslation(b_pos)
            self._res.clear()
            d = coal.distance(geom, self._tf_a, body.geometry, self._tf_b, self._req, self._res)
            if d > self.horizon_m:
                continue
            w_obs = np.asarray(self._res.getNearestPoint1())
            w_body = np.asarray(self._res.getNearestPoint2())
            n = w_body - w_obs
            nn = math.sqrt(float(n @ n))
            n = n / nn if nn > 1e-12 else np.asarray(self._res.normal, dtype=np.float64)
            if cable < 0:
                lever = w_body - p
                scale = 1.0
            else:
                sv = seg[cable]
                scale = min(1.0, max(0.0, float((w_body - exits[cable]) @ sv / (sv @ sv))))
                lever = attach[cable] - p
            grad = np.empty(6)
            grad[:3] = scale * n
            grad[3:] = scale * _cross(lever, n)
            found.append((d, grad, f"{body.name} / {name}"))
        found.sort(key=lambda e: e[0])
        k = min(len(found), len(dist_out))
        for i in range(k):
            dist_out[i] = found[i][0]
            grad_out[i] = found[i][1]
            if names_out is not None:
                names_out.append(found[i][2])
        return k
