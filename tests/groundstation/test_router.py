"""groundstation.launch.router: the port the router bound, found in /proc and filled in."""

from __future__ import annotations

import socket

import pytest

from groundstation.launch.router import bound_endpoints, listening_tcp_ports


def test_listening_ports_are_this_process_s_listening_sockets() -> None:
    with socket.socket() as listening, socket.socket() as bound_only:
        listening.bind(("127.0.0.1", 0))
        listening.listen()
        bound_only.bind(("127.0.0.1", 0))
        ports = listening_tcp_ports()
        assert listening.getsockname()[1] in ports
        assert bound_only.getsockname()[1] not in ports  # bound, not listening


def test_the_one_port_zero_endpoint_gets_the_port_no_other_names() -> None:
    listen = ["tcp/10.0.0.1:7448", "tls/127.0.0.1:0", "unixsock-stream/run/r.sock"]
    assert bound_endpoints(listen, {7448, 40001}) == [
        "tcp/10.0.0.1:7448", "tls/127.0.0.1:40001", "unixsock-stream/run/r.sock"
    ]  # fmt: skip
    assert bound_endpoints(["tcp/127.0.0.1:7448"], {7448}) == ["tcp/127.0.0.1:7448"]
    with pytest.raises(RuntimeError, match="cannot tell the port"):
        bound_endpoints(["tcp/127.0.0.1:0"], {40001, 40002})
