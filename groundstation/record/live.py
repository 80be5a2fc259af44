"""The live view: a Foxglove WebSocket server (foxglove-sdk) with the recorder's derived channels.

``swarm gs record FILE --live PORT`` serves, while it records, the channels a viewer needs:
the scenes of :mod:`groundstation.record.scene` (``foxglove.SceneUpdate``, protobuf, the same bytes
as in the file) and ``/derived/metrics`` (JSON, the same rows).  Open it in the Foxglove app
with "Open connection" -> ``ws://HOST:PORT`` and the layout
``groundstation/record/foxglove/layout.json``.
The channels are advertised as soon as the server starts, so a viewer may connect before the
mission does.
"""

from __future__ import annotations

from typing import Any

import foxglove
from foxglove.channels import SceneUpdateChannel

from groundstation.record.scene import SCENE_TOPICS

METRICS_TOPIC = "/derived/metrics"


class LiveError(ValueError):
    """The server could not start (a taken port, a bad host): one line, exit code 2."""


class LiveView:
    """A WebSocket server on its own foxglove-sdk context (nothing global is touched)."""

    def __init__(self, host: str, port: int, name: str, metrics_schema: bytes) -> None:
        self.context = foxglove.Context()
        self.channels: dict[str, Any] = {
            topic: SceneUpdateChannel(topic, context=self.context) for topic in SCENE_TOPICS
        }
        self.channels[METRICS_TOPIC] = foxglove.Channel(
            METRICS_TOPIC,
            message_encoding="json",
            schema=foxglove.Schema(
                name="cvt_swarm.Metrics", encoding="jsonschema", data=metrics_schema
            ),
            context=self.context,
        )
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=self.context
            )
        except Exception as exc:  # the SDK raises its own error types for bind failures
            raise LiveError(f"--live: cannot serve on {host}:{port}: {exc}") from None
        self.host = host

    @property
    def port(self) -> int:
        return int(self.server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def log(self, topic: str, message: Any, log_ns: int) -> None:
        """A scene (``SceneUpdate``) or a metrics row (JSON bytes) on its channel."""
        self.channels[topic].log(message, log_time=log_ns)

    def stop(self) -> None:
        self.server.stop()
