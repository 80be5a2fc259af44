"""The JSON Schemas of the channels the recorder writes itself (not the Zenoh topics': those
are in :data:`agent.net.topics.TOPICS`): the decoded mirrors of the binary topics, liveliness,
the derived metrics, the recorder's own counters and any unknown JSON topic."""

from __future__ import annotations

import functools
import json
from typing import Any

from agent.codec.control import INTEGER, INTEGERS, NUMBER, POINT, STRING, schema_object

DECODED: dict[str, dict[str, Any]] = {
    "cvt_swarm.decoded.Message": schema_object(
        sender=INTEGER,
        step=INTEGER,
        position=POINT,
        degree=INTEGER,
        progress=NUMBER,
        overspeed=schema_object(x=NUMBER, z=NUMBER),
        velocity=schema_object(x=NUMBER, z=NUMBER),
        region_stamp=INTEGER,
        region_progress=NUMBER,
        region_progress_prev=NUMBER,
        flood=schema_object(ages={"type": "array"}, values={"type": "array"}),
    ),
    "cvt_swarm.decoded.Batch": schema_object(
        step=INTEGER, receiver=INTEGER, senders=INTEGERS, sent_ns=INTEGERS
    ),
    "cvt_swarm.decoded.Tick": schema_object(step=INTEGER, broadcast=NUMBER),
    "cvt_swarm.decoded.Truth": schema_object(
        stamp=INTEGER,
        vehicles={
            "type": "array",
            "items": schema_object(index=INTEGER, north_m=NUMBER, east_m=NUMBER),
        },
    ),
    "cvt_swarm.Alive": schema_object(
        key=STRING, role=STRING, id=INTEGER, alive={"type": "boolean"}
    ),
    # netsim.sim.evaluation.METRIC_COLUMNS, and who was in the step
    "cvt_swarm.Metrics": schema_object(
        step=INTEGER,
        alive=INTEGER,
        progress=NUMBER,
        progress_spread=NUMBER,
        coverage_disk=NUMBER,
        coverage_cell=NUMBER,
        n_min=NUMBER,
        e_max=NUMBER,
        d_max=NUMBER,
        region_d=NUMBER,
        connected={"type": "boolean"},
        collisions=INTEGER,
        residual=NUMBER,
        v=NUMBER,
        o=NUMBER,
        live=INTEGERS,
    ),
    # /recorder/stats, written at every flush: what a SIGKILLed recording still tells
    "cvt_swarm.RecorderStats": schema_object(
        messages=INTEGER, dropped=INTEGER, undecodable=INTEGER, queue_limit=INTEGER
    ),
    # /recorder/gap, first in a segment that continues a recording whose recorder died: the
    # time nothing was recorded (from the previous file's end, as its recorder last flushed)
    "cvt_swarm.RecorderGap": schema_object(
        previous=STRING, since_unix_s=NUMBER, until_unix_s=NUMBER
    ),
    "cvt_swarm.Other": {"type": "object"},
}


def dumps(obj: Any) -> bytes:
    """Compact JSON, no NaN (what every JSON channel carries)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


@functools.cache  # the recorder asks for it at every JSON write
def schema_bytes(name: str) -> bytes:
    """The JSON Schema ``name`` of :data:`DECODED`, encoded."""
    return dumps(DECODED[name])
