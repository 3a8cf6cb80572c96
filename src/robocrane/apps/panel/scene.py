"""The panel's 3-D view: the upper structure and its exit points, the obstacles, the
platform triangle with its payload and tool frames, the six cables coloured by their
tension margin, and a ghost platform for the preview.

Everything is drawn in the base frame {B} (Z down: the scene's up is −Z). Rotations go to
viser as ``wxyz`` quaternions, converted here and only here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.apps.panel.logic import margin_colour

FloatArray = NDArray[np.float64]

OBSTACLE_RGB = (150, 150, 160)
PLATFORM_RGB = (70, 130, 220)
GHOST_RGB = (255, 170, 40)
AHEAD_RGB = (120, 200, 255)


def wxyz(rotation: FloatArray) -> FloatArray:
    """The unit quaternion (w, x, y, z) of a rotation matrix."""
    r = np.asarray(rotation, dtype=np.float64)
    tr = float(np.trace(r))
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2.0
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2.0
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2.0
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    return out / np.linalg.norm(out) * (1.0 if out[0] >= 0 else -1.0)


def cylinder_mesh(radius: float, half_length: float, n: int = 24) -> tuple[FloatArray, Any]:
    """Vertices and faces of a closed cylinder along its local Z."""
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    top = np.hstack([ring, np.full((n, 1), -half_length)])
    bottom = np.hstack([ring, np.full((n, 1), half_length)])
    verts = np.vstack([top, bottom, [[0, 0, -half_length], [0, 0, half_length]]])
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + i], [j, n + j, n + i], [2 * n, j, i], [2 * n + 1, n + i, n + j]]
    return verts, np.array(faces, dtype=np.uint32)


def platform_mesh(points: FloatArray) -> tuple[FloatArray, Any]:
    """A flat polygon through the attachment points (a fan about their centroid), both
    sides."""
    pts = np.asarray(points, dtype=np.float64)
    c = pts.mean(axis=0)
    ang = np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0])
    order = np.argsort(ang)
    verts = np.vstack([c, pts[order]])
    n = len(pts)
    faces = [[0, 1 + i, 1 + (i + 1) % n] for i in range(n)]
    faces += [[0, 1 + (i + 1) % n, 1 + i] for i in range(n)]
    return verts, np.array(faces, dtype=np.uint32)


def cable_segments(crane: Any, pose: FloatArray) -> FloatArray:
    """``(6, 2, 3)``: each cable from its exit point to its attachment point at ``pose``."""
    attach = pose[:3, :3] @ crane.platform_points.T + pose[:3, 3:4]
    return np.stack([crane.base_points, attach.T], axis=1)


def cable_colours(tensions: FloatArray, t_min: float, t_max: float) -> Any:
    rgb = np.array([margin_colour(float(t), t_min, t_max) for t in tensions])
    return (np.repeat(rgb[:, None, :], 2, axis=1) * 255).astype(np.uint8)


class CraneScene:
    """The shared 3-D scene of one panel server (all browsers see it).

    Args:
        scene: the viser server's scene API.
        crane: the model.
        payload_half: the payload box's half sizes [m] (None: a small marker).
        payload_com: its centre in {P} [m].
    """

    def __init__(self, scene: Any, crane: Any, payload_half: Any = None,
                 payload_com: Any = (0.0, 0.0, 0.0), payload_mass: float = 0.0) -> None:
        self.crane = crane
        self.t_min = float(crane.cables.t_min_n)
        self.t_max = float(crane.cables.t_max_n)
        s = self.scene = scene
        s.set_up_direction("-z")
        s.add_frame("/base", axes_length=0.5, axes_radius=0.02)
        base = crane.base_points
        s.add_point_cloud("/structure/exits", points=base.astype(np.float32),
                          colors=np.tile(np.array([[230, 60, 60]], np.uint8), (6, 1)),
                          point_size=0.06)
        ring = np.stack([base, np.roll(base, -1, axis=0)], axis=1)
        s.add_line_segments("/structure/frame", points=ring.astype(np.float32),
                            colors=(90, 90, 90), thickness=0.04)
        for i, p in enumerate(base):
            s.add_label(f"/structure/exit-{i + 1}", f"{i + 1}", position=tuple(p))
        for o in crane.obstacles:
            half = np.asarray(o.half_extents_m, dtype=np.float64)
            kw = {"wxyz": wxyz(o.pose[:3, :3]), "position": tuple(o.pose[:3, 3])}
            if o.shape == "box":
                s.add_box(f"/obstacles/{o.name}", color=OBSTACLE_RGB,
                          dimensions=tuple(2.0 * half), opacity=0.55, **kw)
            else:
                v, f = cylinder_mesh(float(half[0]), float(half[2]))
                s.add_mesh_simple(f"/obstacles/{o.name}", vertices=v, faces=f,
                                  color=OBSTACLE_RGB, opacity=0.7, **kw)
        v, f = platform_mesh(crane.platform_points)
        self.platform = s.add_frame("/platform", axes_length=0.35, axes_radius=0.015,
                                    wxyz=wxyz(crane.home[:3, :3]),
                                    position=tuple(crane.home[:3, 3]))
        s.add_mesh_simple("/platform/body", vertices=v, faces=f, color=PLATFORM_RGB,
                          side="double")
        com = np.asarray(payload_com, dtype=np.float64)
        if payload_half is not None:
            s.add_box("/platform/payload", color=(200, 120, 60),
                      dimensions=tuple(2.0 * np.asarray(payload_half)), position=tuple(com),
                      opacity=0.8)
        elif payload_mass > 0.0:
            s.add_icosphere("/platform/payload", radius=0.08, color=(200, 120, 60),
                            position=tuple(com))
        for name, tool in sorted(crane.tools.items()):
            s.add_frame(f"/platform/tools/{name}", axes_length=0.2, axes_radius=0.01,
                        wxyz=wxyz(tool[:3, :3]), position=tuple(tool[:3, 3]))
            s.add_label(f"/platform/tools/{name}/label", name, position=(0.0, 0.0, 0.05))
        seg = cable_segments(crane, crane.home)
        self.cables = s.add_line_segments("/cables", points=seg.astype(np.float32),
                                          colors=cable_colours(np.full(6, np.nan), 0, 1),
                                          thickness=0.03)
        self.ghost = s.add_frame("/ghost", show_axes=True, axes_length=0.25,
                                 axes_radius=0.01, visible=False)
        s.add_mesh_simple("/ghost/body", vertices=v, faces=f, color=GHOST_RGB, opacity=0.45,
                          side="double")
        self.ghost_cables = s.add_line_segments("/ghost_cables", points=seg.astype(np.float32),
                                                colors=(255, 170, 40), thickness=0.02,
                                                visible=False)
        self.ahead = s.add_frame("/ahead", show_axes=False, visible=False)
        s.add_mesh_simple("/ahead/body", vertices=v, faces=f, color=AHEAD_RGB, opacity=0.3,
                          side="double")
        self.ahead_cables = s.add_line_segments("/ahead_cables",
                                                points=seg.astype(np.float32),
                                                colors=AHEAD_RGB, thickness=0.015,
                                                visible=False)

    def update(self, pose: FloatArray, tensions: FloatArray) -> None:
        """The platform at ``pose``, its cables coloured by ``tensions``."""
        self.platform.wxyz = wxyz(pose[:3, :3])
        self.platform.position = tuple(pose[:3, 3])
        self.cables.points = cable_segments(self.crane, pose).astype(np.float32)
        self.cables.colors = cable_colours(tensions, self.t_min, self.t_max)

    def show_ghost(self, pose: FloatArray | None, tensions: FloatArray | None = None) -> None:
        """The previewed target (None: hidden), its cables coloured by its tensions."""
        if pose is None:
            self.ghost.visible = False
            self.ghost_cables.visible = False
            return
        self.ghost.wxyz = wxyz(pose[:3, :3])
        self.ghost.position = tuple(pose[:3, 3])
        self.ghost_cables.points = cable_segments(self.crane, pose).astype(np.float32)
        t = np.full(6, np.nan) if tensions is None else tensions
        self.ghost_cables.colors = cable_colours(t, self.t_min, self.t_max)
        self.ghost.visible = True
        self.ghost_cables.visible = True

    def show_ahead(self, pose: FloatArray | None, tensions: FloatArray | None = None) -> None:
        """Where the current command leads in a second (None: hidden), its cables coloured
        by the tensions there."""
        if pose is None:
            self.ahead.visible = False
            self.ahead_cables.visible = False
            return
        self.ahead.wxyz = wxyz(pose[:3, :3])
        self.ahead.position = tuple(pose[:3, 3])
        self.ahead_cables.points = cable_segments(self.crane, pose).astype(np.float32)
        t = np.full(6, np.nan) if tensions is None else tensions
        self.ahead_cables.colors = cable_colours(t, self.t_min, self.t_max)
        self.ahead.visible = True
        self.ahead_cables.visible = True


__all__ = ["CraneScene", "cable_segments", "cylinder_mesh", "platform_mesh", "wxyz"]
