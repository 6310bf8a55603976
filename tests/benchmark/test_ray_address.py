"""``--ray HOST:PORT`` is checked before any output: a port that accepts and says nothing (no Ray
head there) is refused within the stated connect time, not after Ray's minutes of retries."""

import socket
import threading
import time

import pytest

from escp_drake.benchmark import ray_runner


def _listener(answer: bytes = b""):
    """A loopback listener that accepts, sends ``answer`` and keeps the connection open."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    held = []

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            if answer:
                conn.sendall(answer)
            held.append(conn)

    threading.Thread(target=serve, daemon=True).start()
    return srv, held


@pytest.mark.parametrize(
    "answer, says", [(b"", "no answer within 1 s"), (b"HTTP/1.1 400 Bad\r\n", "its answer is not HTTP/2")]
)
def test_an_open_port_that_is_not_a_ray_head_is_refused_in_bounded_time(monkeypatch, answer, says):
    monkeypatch.setattr(ray_runner, "CONNECT_TIMEOUT", 1.0)
    srv, held = _listener(answer)
    port = srv.getsockname()[1]
    start = time.perf_counter()
    try:
        with pytest.raises(ValueError, match=f"is not a Ray head's \\({says}"):
            ray_runner.check_reachable(f"127.0.0.1:{port}")
    finally:
        srv.close()
        for c in held:
            c.close()
    assert time.perf_counter() - start < 5.0


def test_a_grpc_server_passes_the_check(monkeypatch):
    """A server that answers the HTTP/2 preface with a SETTINGS frame, as gRPC does."""
    monkeypatch.setattr(ray_runner, "CONNECT_TIMEOUT", 1.0)
    srv, held = _listener(bytes([0, 0, 0, 4, 0, 0, 0, 0, 0]))
    try:
        ray_runner.check_reachable(f"127.0.0.1:{srv.getsockname()[1]}")
    finally:
        srv.close()
        for c in held:
            c.close()
