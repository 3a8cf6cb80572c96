"""The command channel's messages: one JSON object per line, each way.

Requests (client → controller), each with an optional ``id`` that the reply repeats:

=================================================  ========================================
request                                            reply
=================================================  ========================================
``{"op": "hello", "client": "ctl"}``               ``{"ok": true, "info": {...}}``: the
                                                   model, payload, limits, settings, tools,
                                                   the snapshot's shared memory
``{"op": "status"}``                               ``{"ok": true, "status": {...}}``
``{"op": "command", "name": "rate:0.3",``          ``{"ok": true, "applied": true, "mode":
``"source": "panel"}``                             "rate"}``, or ``"applied": false`` and
                                                   ``"refusal": "why"``
``{"op": "tune", "name": "smoothness",``           as for ``command`` (engineering mode:
``"value": 0.1}``                                  the QP's objective weights)
=================================================  ========================================

Anything else — not JSON, not an object, an unknown ``op``, a command name the
controller does not know, a line longer than :data:`MAX_LINE_BYTES` — gets
``{"ok": false, "error": "what is wrong"}`` and changes nothing.
"""

from __future__ import annotations

import json
import math
from typing import Any

from robocrane.errors import RobocraneError

MAX_LINE_BYTES = 8192
"""The longest request line a controller reads (longer: an error, and the connection
closed)."""
OPS = ("hello", "status", "command", "tune")
"""The requests a controller answers."""


class ChannelError(RobocraneError):
    """The command channel cannot be reached, or answered with an error."""


def encode(message: dict[str, Any]) -> bytes:
    """One message as a line (NaN and infinities as null: the other side is JSON)."""
    return (json.dumps(_finite(message), separators=(",", ":")) + "\n").encode()


def _finite(o: Any) -> Any:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    return o


def decode_request(line: bytes) -> tuple[dict[str, Any] | None, str]:
    """``(request, "")`` for a well-formed request line, else ``(None, why)``."""
    if len(line) > MAX_LINE_BYTES:
        return None, f"request longer than {MAX_LINE_BYTES} bytes"
    try:
        req = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        return None, f"not a JSON request ({exc}); send one JSON object per line"
    if not isinstance(req, dict):
        return None, "a request is a JSON object, e.g. {\"op\": \"status\"}"
    op = req.get("op")
    if op not in OPS:
        return None, f"unknown op {op!r} (one of {', '.join(OPS)})"
    if op == "command" and not isinstance(req.get("name"), str):
        return None, "a command request needs \"name\": a command string"
    if op == "tune":
        value = req.get("value")
        if not isinstance(req.get("name"), str) or isinstance(value, bool) \
                or not isinstance(value, int | float):
            return None, "a tune request needs \"name\" (a string) and \"value\" (a number)"
    return req, ""


__all__ = ["MAX_LINE_BYTES", "OPS", "ChannelError", "decode_request", "encode"]
