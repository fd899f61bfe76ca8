"""A corpus of malformed requests against the real server: every one gets a 4xx with a
message (never a 500), and nothing is stored."""

from __future__ import annotations

import http.client
import json

import pytest
import requests

from labelling_app.client import LabellerClient
from labelling_app.db import connect
from labelling_app.server import serve_in_thread
from labelling_app.study import add_labeller, make_app

DEEP = 10_000


def _task_fields(bad: dict) -> dict:
    return {"task_key": "{key}", "image_id": "{image}", "ranking": [0, 1, 2, 3, 4], **bad}


# (name, raw body or a dict whose "{key}"/"{image}" are filled with a real task's)
CORPUS: list[tuple[str, object]] = [
    ("empty", b""),
    ("not json", b"{not json"),
    ("truncated", b'{"task_key": '),
    ("null", b"null"),
    ("list", b"[1, 2]"),
    ("string", b'"task"'),
    ("number", b"42"),
    ("not utf-8", b'{"task_key": "\xff\xfe"}'),
    ("utf-16 bytes", '{"task_key": "k"}'.encode("utf-16")),
    ("nested lists", b"[" * DEEP + b"]" * DEEP),
    ("nested objects", b'{"a":' * 6000 + b"1" + b"}" * 6000),
    ("nested in a field", b'{"task_key": ' + b"[" * DEEP + b"]" * DEEP + b"}"),
    ("huge integer", b'{"ranking": [' + b"9" * 5000 + b', 1, 2, 3, 4]}'),
    ("NaN", b'{"task_key": "{key}", "image_id": "{image}", "ranking": [NaN, 1, 2, 3, 4]}'),
    ("too large", b'{"pad": "' + b"x" * 40_000 + b'"}'),
    ("far too large", b'{"pad": "' + b"x" * 5_000_000 + b'"}'),
    ("task_key list", _task_fields({"task_key": ["a", "b"]})),
    ("task_key object", _task_fields({"task_key": {"$ne": None}})),
    ("task_key number", _task_fields({"task_key": 12345})),
    ("task_key bool", _task_fields({"task_key": True})),
    ("task_key null", _task_fields({"task_key": None})),
    ("task_key surrogate", b'{"task_key": "\\ud800", "image_id": "{image}", "ranking": [0, 1, 2, 3, 4]}'),
    ("task_key long", _task_fields({"task_key": "k" * 10_000})),
    ("image_id list", _task_fields({"image_id": ["x"]})),
    ("image_id object", _task_fields({"image_id": {"a": 1}})),
    ("image_id surrogate", b'{"task_key": "{key}", "image_id": "\\udfff", "ranking": [0, 1, 2, 3, 4]}'),
    ("image_id long", _task_fields({"image_id": "i" * 20_000})),
    ("ranking string", _task_fields({"ranking": "01234"})),
    ("ranking object", _task_fields({"ranking": {"0": 1}})),
    ("ranking nested", _task_fields({"ranking": [[0], [1], [2], [3], [4]]})),
    ("ranking floats", _task_fields({"ranking": [0.0, 1.5, 2, 3, 4]})),
    ("ranking big ints", _task_fields({"ranking": [2**63, 2**64, 2, 3, 4]})),
    ("ranking negative", _task_fields({"ranking": [-1, 1, 2, 3, 4]})),
    ("ranking long", _task_fields({"ranking": list(range(5000))})),
    ("unsure string", _task_fields({"unsure": "false"})),
    ("unsure number", _task_fields({"unsure": 0})),
]
ENDPOINT_CORPUS = {
    "/api/tasks/reorder": [
        ("order list of lists", {"task_key": "{key}", "order": [[0, 1, 2, 3, 4]]}),
        ("via object", {"task_key": "{key}", "order": [0, 1, 2, 3, 4], "via": {"a": 1}}),
        ("via surrogate", b'{"task_key": "{key}", "order": [0, 1, 2, 3, 4], "via": "\\ud800"}'),
        ("task_key list", {"task_key": [1], "order": [0, 1, 2, 3, 4]}),
        ("task_key surrogate", b'{"task_key": "\\udbff", "order": [0, 1, 2, 3, 4]}'),
    ],
    "/api/undo": [
        ("ranking_id string", {"ranking_id": "1"}),
        ("ranking_id list", {"ranking_id": [1]}),
        ("ranking_id float", {"ranking_id": 1.0}),
        ("ranking_id bool", {"ranking_id": True}),
        ("nested", b"[" * DEEP + b"]" * DEEP),
        ("list", b"[]"),
    ],
}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from .conftest import make_study

    study = make_study(tmp_path_factory.mktemp("bad"), n_photos=3)
    base, stop = serve_in_thread(make_app(study.db, study.instance))
    client = LabellerClient.sign_in(add_labeller(study.db, "Mallory", base))
    task = client.next_task()
    yield base, study.db, client, task
    stop()


def _stored(db) -> tuple[int, int]:
    conn = connect(db)
    try:
        rankings = conn.execute("SELECT count(*) FROM rankings").fetchone()[0]
        events = conn.execute("SELECT count(*) FROM events WHERE kind IN ('submitted', 'reordered', 'undone')"
                              ).fetchone()[0]
        return rankings, events
    finally:
        conn.close()


def _fill(body: object, task: dict) -> bytes:
    if isinstance(body, bytes):
        raw = body
    else:
        raw = json.dumps(body).encode()
    return raw.replace(b"{key}", task["task_key"].encode()).replace(b"{image}", task["image_id"].encode())


CASES = [("/api/submit", name, body) for name, body in CORPUS] + [
    (path, name, body) for path, cases in ENDPOINT_CORPUS.items() for name, body in cases]


@pytest.mark.parametrize("path, name, body", CASES, ids=[f"{p.rsplit('/', 1)[1]}-{n}" for p, n, _ in CASES])
def test_malformed_body_is_4xx_with_a_message_and_stores_nothing(server, path, name, body):
    base, db, client, task = server
    before = _stored(db)
    raw = _fill(body, task)
    if len(raw) > 32 * 1024:
        # refused from Content-Length before the body is read; the body is not sent, as a
        # body the server leaves unread turns its close into a reset that can eat the reply
        status, text = _headers_only(base, path, len(raw), client)
        assert status == 413 and "larger than this server accepts" in text
        assert _stored(db) == before
        return
    r = client.http.post(base + path, data=raw, timeout=30,
                         headers={"X-CSRF-Token": client.csrf_token, "Content-Type": "application/json"})
    assert 400 <= r.status_code < 500, (name, r.status_code, r.text[:300])
    if r.status_code == 413:  # refused by waitress before the app: plain text
        assert "larger than this server accepts" in r.text
    else:
        message = r.json()["message"]
        assert len(message) > 10 and len(message) < 500, message
    assert _stored(db) == before


def _headers_only(base: str, path: str, length: int, client) -> tuple[int, str]:
    host, port = base.removeprefix("http://").split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=10)
    conn.putrequest("POST", path)
    conn.putheader("Cookie", "; ".join(f"{c.name}={c.value}" for c in client.http.cookies))
    conn.putheader("X-CSRF-Token", client.csrf_token)
    conn.putheader("Content-Type", "application/json")
    conn.putheader("Content-Length", str(length))
    conn.endheaders()
    r = conn.getresponse()
    text = r.read().decode()
    conn.close()
    return r.status, text


def test_the_corpus_left_the_api_working(server):
    base, db, client, task = server
    rec = client.submit(task, [4, 3, 2, 1, 0])
    assert rec["duplicate"] is False and _stored(db)[0] == 1


@pytest.mark.parametrize("value", ["é-not-ascii".encode("latin-1"), b"\xff\xfe\xfd", b"x" * 5000])
def test_odd_csrf_header_is_403_not_500(server, value):
    base, db, client, _task = server
    host, port = base.removeprefix("http://").split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=10)
    cookie = "; ".join(f"{c.name}={c.value}" for c in client.http.cookies)
    conn.putrequest("POST", "/api/undo")
    conn.putheader("Cookie", cookie)
    conn.putheader("X-CSRF-Token", value)
    conn.putheader("Content-Type", "application/json")
    conn.putheader("Content-Length", "2")
    conn.endheaders(b"{}")
    r = conn.getresponse()
    assert r.status == 403 and b"CSRF" in r.read()
    conn.close()


@pytest.mark.parametrize("path", ["/api/images/%ED%A0%80", "/api/images/%FF", "/s/%ED%A0%80", "/s/" + "a" * 4000,
                                  "/api/images/" + "i" * 4000])
def test_odd_paths_are_4xx(server, path):
    base, _db, client, _task = server
    r = client.http.get(base + path, timeout=10)
    assert 400 <= r.status_code < 500, (path, r.status_code)
    assert requests.get(base + path, timeout=10).status_code < 500
