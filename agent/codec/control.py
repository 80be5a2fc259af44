"""JSON control payloads (commands, acknowledgements, reports): compact on the way out,
decoded strictly on the way in.  The topics they travel on are :mod:`agent.net.topics`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

MAX_CONTROL_BYTES = 64 * 1024


class ControlError(ValueError):
    """A control payload (command, relay report, telemetry) that is not valid."""


def encode_json_object(data: Mapping[str, Any]) -> bytes:
    """The compact JSON of a report (telemetry, status, relay and vehicle stats)."""
    return json.dumps(data, separators=(",", ":")).encode()


def decode_json_object(payload: bytes, what: str) -> dict:
    """A JSON object from a control payload, or ControlError."""
    if len(payload) > MAX_CONTROL_BYTES:
        raise ControlError(f"{what}: {len(payload)} bytes exceeds {MAX_CONTROL_BYTES}")
    try:
        data = json.loads(bytes(payload).decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ControlError(f"{what}: not JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ControlError(f"{what}: must be a JSON object")
    return data


def schema_object(**properties: Any) -> dict[str, Any]:
    """A JSON Schema object with these properties (the recorder's MCAP schemas)."""
    return {"type": "object", "properties": properties}


NUMBER: dict[str, Any] = {"type": "number"}
INTEGER: dict[str, Any] = {"type": "integer"}
STRING: dict[str, Any] = {"type": "string"}
POINT: dict[str, Any] = {"type": "array", "items": NUMBER, "minItems": 2, "maxItems": 2}
INTEGERS: dict[str, Any] = {"type": "array", "items": INTEGER}
