"""JSON schemas of the session log's channels.

robocrane's own channels get a schema inferred from their first message
(:func:`infer_schema`): the message builders in :mod:`robocrane.apps.log.channels`
are the one declaration of what a channel holds, so a field added there appears
in the schema without a second edit. Foxglove's well-known schemas
(``foxglove.FrameTransform``, ``foxglove.SceneUpdate``) are written out here for
the parts the log uses; Foxglove and Lichtblick recognise them by name and show
the log in a 3-D panel.
"""

from __future__ import annotations

from typing import Any

JSON = dict[str, Any]


def infer_schema(name: str, message: JSON, descriptions: dict[str, str] | None = None) -> JSON:
    """A JSON schema (draft 2020-12 subset) for messages shaped like ``message``."""
    schema = _infer(message)
    schema["title"] = name
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    if descriptions:
        for key, text in descriptions.items():
            if key in schema["properties"]:
                schema["properties"][key]["description"] = text
    return schema


def _infer(v: Any) -> JSON:
    if isinstance(v, bool):
        return {"type": "boolean"}
    if isinstance(v, int):
        return {"type": "integer"}
    if isinstance(v, float) or v is None:
        return {"type": ["number", "null"]}
    if isinstance(v, str):
        return {"type": "string"}
    if isinstance(v, list | tuple):
        return {"type": ["array", "null"], "items": _infer(v[0]) if v else {}}
    if isinstance(v, dict):
        return {"type": "object", "properties": {str(k): _infer(x) for k, x in v.items()}}
    raise TypeError(f"cannot describe {type(v).__name__} in a JSON schema")


# -- Foxglove's well-known schemas (the fields the log writes) --------------------------
def _obj(title: str | None, props: JSON, required: list[str] | None = None) -> JSON:
    out: JSON = {"type": "object", "properties": props}
    if title:
        out["title"] = title
    if required is not None:
        out["required"] = required
    return out


NUMBER: JSON = {"type": "number"}
TIME = _obj("time", {"sec": {"type": "integer", "minimum": 0},
                     "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
DURATION = _obj("duration", {"sec": {"type": "integer"},
                             "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
VECTOR3 = _obj("foxglove.Vector3", {k: NUMBER for k in "xyz"}, list("xyz"))
POINT3 = _obj("foxglove.Point3", {k: NUMBER for k in "xyz"}, list("xyz"))
QUATERNION = _obj("foxglove.Quaternion", {k: NUMBER for k in "xyzw"}, list("xyzw"))
COLOR = _obj("foxglove.Color", {k: NUMBER for k in "rgba"}, list("rgba"))
POSE = _obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION},
            ["position", "orientation"])


def _array(item: JSON) -> JSON:
    return {"type": "array", "items": item}


FRAME_TRANSFORM = _obj("foxglove.FrameTransform", {
    "timestamp": TIME, "parent_frame_id": {"type": "string"},
    "child_frame_id": {"type": "string"}, "translation": VECTOR3, "rotation": QUATERNION,
}, ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"])

LINE_PRIMITIVE = _obj("foxglove.LinePrimitive", {
    "type": {"title": "foxglove.LineType", "oneOf": [
        {"title": "LINE_STRIP", "const": 0}, {"title": "LINE_LOOP", "const": 1},
        {"title": "LINE_LIST", "const": 2}]},
    "pose": POSE, "thickness": NUMBER, "scale_invariant": {"type": "boolean"},
    "points": _array(POINT3), "color": COLOR, "colors": _array(COLOR),
    "indices": _array({"type": "integer", "minimum": 0}),
}, ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"])
CUBE_PRIMITIVE = _obj("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR},
                      ["pose", "size", "color"])
SPHERE_PRIMITIVE = _obj("foxglove.SpherePrimitive",
                        {"pose": POSE, "size": VECTOR3, "color": COLOR}, ["pose", "size", "color"])
CYLINDER_PRIMITIVE = _obj("foxglove.CylinderPrimitive", {
    "pose": POSE, "size": VECTOR3, "bottom_scale": NUMBER, "top_scale": NUMBER, "color": COLOR,
}, ["pose", "size", "bottom_scale", "top_scale", "color"])
TEXT_PRIMITIVE = _obj("foxglove.TextPrimitive", {
    "pose": POSE, "billboard": {"type": "boolean"}, "font_size": NUMBER,
    "scale_invariant": {"type": "boolean"}, "color": COLOR, "text": {"type": "string"},
}, ["pose", "billboard", "font_size", "scale_invariant", "color", "text"])
SCENE_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": DURATION, "frame_locked": {"type": "boolean"},
    "metadata": _array(_obj("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                       "value": {"type": "string"}})),
    "lines": _array(LINE_PRIMITIVE), "cubes": _array(CUBE_PRIMITIVE),
    "spheres": _array(SPHERE_PRIMITIVE), "cylinders": _array(CYLINDER_PRIMITIVE),
    "texts": _array(TEXT_PRIMITIVE), "arrows": _array({}), "triangles": _array({}),
    "models": _array({}),
}, ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata"])
SCENE_UPDATE = _obj("foxglove.SceneUpdate", {
    "deletions": _array(_obj("foxglove.SceneEntityDeletion", {
        "timestamp": TIME, "type": {"oneOf": [{"title": "MATCHING_ID", "const": 0},
                                              {"title": "ALL", "const": 1}]},
        "id": {"type": "string"}})),
    "entities": _array(SCENE_ENTITY),
})

WELL_KNOWN = {s["title"]: s for s in (FRAME_TRANSFORM, SCENE_UPDATE)}
"""Foxglove's schemas by name."""

__all__ = ["FRAME_TRANSFORM", "SCENE_UPDATE", "WELL_KNOWN", "infer_schema"]
