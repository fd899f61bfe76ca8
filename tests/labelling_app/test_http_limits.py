"""Connection and body limits of the real waitress server, over raw sockets on 127.0.0.0/8.

Slow clients and floods come from their own loopback addresses (127.0.0.10 and up), the
normal request from 127.0.0.2, as a study's labellers come from their own machines.
Every wait is bounded; nothing asserts a duration except as a generous upper bound.
"""

from __future__ import annotations

import http.client
import socket
import time

import pytest

from labelling_app.server import ServerLimits, serve_in_thread
from labelling_app.study import make_app


def _open(base: str, source: str) -> socket.socket:
    host, port = base.removeprefix("http://").split(":")
    s = socket.create_connection((host, int(port)), timeout=10, source_address=(source, 0))
    return s


def _get(base: str, path: str = "/", source: str = "127.0.0.2", timeout: float = 10.0) -> http.client.HTTPResponse:
    host, port = base.removeprefix("http://").split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=timeout, source_address=(source, 0))
    conn.request("GET", path)
    resp = conn.getresponse()
    resp.read()
    conn.close()
    return resp


def _still_open(s: socket.socket) -> bool:
    s.setblocking(False)
    try:
        return s.recv(1) != b""  # data would be a response: unexpected, but open
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        s.setblocking(True)


@pytest.fixture
def serve(study):
    stops = []

    def start(limits: ServerLimits | None = None, **config):
        base, stop = serve_in_thread(make_app(study.db, study.instance, **config), limits=limits)
        stops.append(stop)
        return base

    yield start
    for stop in stops:
        stop()


def test_110_slow_clients_do_not_block_a_normal_request(serve):
    """The issue's attack: 110 connections that each trickle header lines (waitress's default
    limit was 100 connections in all; the 101st client waited until they gave up)."""
    base = serve()
    slow = []
    try:
        for i in range(110):
            s = _open(base, f"127.0.0.{10 + i // 10}")  # 11 hosts, 10 connections each
            s.sendall(b"GET / HTTP/1.1\r\nHost: study\r\n")
            slow.append(s)
        for s in slow:  # every one is still sending its request, a line at a time
            s.sendall(b"X-Slow: 1\r\n")
        t0 = time.monotonic()
        resp = _get(base, "/", timeout=10)
        took = time.monotonic() - t0
        assert resp.status == 200
        assert took < 5, f"a normal request took {took:.1f} s beside 110 slow clients"  # typically ~10 ms
        assert sum(_still_open(s) for s in slow) == 110  # they were not simply dropped to make room
    finally:
        for s in slow:
            s.close()


def test_one_address_cannot_take_every_connection(serve):
    base = serve(ServerLimits(per_address_limit=5))
    held = [_open(base, "127.0.0.3") for _ in range(5)]
    try:
        for s in held:
            s.sendall(b"GET / HTTP/1.1\r\n")
        extra = _open(base, "127.0.0.3")
        extra.settimeout(10)
        reply = b""
        while chunk := extra.recv(4096):  # bounded: the server closes after its 503
            reply += chunk
        assert reply.startswith(b"HTTP/1.1 503") and b"too many open connections from your address" in reply
        assert _get(base, "/", source="127.0.0.2").status == 200  # another client is served
    finally:
        for s in held:
            s.close()


def test_a_request_that_trickles_in_is_cut_off_at_the_deadline(serve):
    base = serve(ServerLimits(request_timeout_s=1, cleanup_interval_s=1))
    s = _open(base, "127.0.0.4")
    s.sendall(b"GET / HTTP/1.1\r\n")
    closed_after = None
    t0 = time.monotonic()
    for _ in range(100):  # at most ~20 s; the server cuts it after 1-3 s
        time.sleep(0.2)
        try:
            s.sendall(b"X: y\r\n")
        except OSError:
            closed_after = time.monotonic() - t0
            break
        if not _still_open(s):
            closed_after = time.monotonic() - t0
            break
    s.close()
    assert closed_after is not None, "the server kept a request that never finished arriving"
    assert _get(base, "/").status == 200


def _raw_post(base: str, headers: bytes, body: bytes = b"", source: str = "127.0.0.5") -> bytes:
    s = _open(base, source)
    s.settimeout(10)
    try:
        s.sendall(b"POST /api/submit HTTP/1.1\r\nHost: study\r\nContent-Type: application/json\r\n" + headers
                  + b"\r\n" + body)
        reply = b""
        # the headers and the body may come in separate segments: read the whole answer
        # (up to its Content-Length, or until the server closes)
        while True:
            head, sep, rest = reply.partition(b"\r\n\r\n")
            if sep:
                length = next((int(line.split(b":", 1)[1]) for line in head.split(b"\r\n")
                               if line.lower().startswith(b"content-length:")), None)
                if length is not None and len(rest) >= length:
                    return reply
            try:
                chunk = s.recv(65536)
            except (ConnectionResetError, TimeoutError):
                return reply
            if not chunk:
                return reply
            reply += chunk
    finally:
        s.close()


def test_an_oversized_body_is_refused_before_it_is_sent(serve, study):
    """50 MB announced, not one byte of it sent: the 413 comes at once (the body is never
    read, so never spooled to the temp disk)."""
    base = serve()
    reply = _raw_post(base, b"Content-Length: 50000000\r\n")
    assert reply.startswith(b"HTTP/1.1 413"), reply[:200]
    assert b"larger than this server accepts (32768 bytes)" in reply
    # chunked, with no length given: cut off as soon as it passes the limit. Waitress counts
    # the raw chunked bytes; send exactly one more than the limit and nothing after it, so
    # no unread data turns the server's close into a reset that could eat the 413
    chunks = b"8000\r\n" + b" " * (32769 - 6)
    reply = _raw_post(base, b"Transfer-Encoding: chunked\r\n", chunks)
    assert reply.startswith(b"HTTP/1.1 413"), reply[:200]


def test_body_limit_is_the_apps_to_the_byte(serve):
    base = serve()
    at_limit = _raw_post(base, b"Content-Length: 32768\r\n", b" " * 32768)
    assert at_limit.split(b"\r\n")[0] != b"HTTP/1.1 413 Request Entity Too Large", at_limit[:200]
    # refused from the header alone (sending the body too would leave it unread, and the
    # server's close a reset that can eat the reply)
    assert _raw_post(base, b"Content-Length: 32769\r\n").startswith(b"HTTP/1.1 413")
