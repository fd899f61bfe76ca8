"""The real waitress server on 127.0.0.1, the Python client and the CLI."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graspkit.cli import main
from labelling_app import add_labeller
from labelling_app.client import APIError, LabellerClient
from labelling_app.db import connect
from labelling_app.server import serve_in_thread
from labelling_app.study import make_app

ROOT = Path(__file__).resolve().parents[2]


def test_client_against_real_server(study):
    app = make_app(study.db, study.instance)
    base, stop = serve_in_thread(app)
    try:
        link = add_labeller(study.db, "Dee", base)
        assert link.startswith(base + "/s/")
        c = LabellerClient.sign_in(link)
        assert [g["id"] for g in c.grasps][:2] == ["open_palm", "medium_wrap"]
        t = c.next_task()
        assert c.image(t)[:3] == b"\xff\xd8\xff"
        c.reorder(t, [4, 3, 2, 1, 0])
        rec = c.submit(t, [4, 3, 2, 1, 0], unsure=True)
        assert rec["duplicate"] is False and c.submit(t, [4, 3, 2, 1, 0], unsure=True)["duplicate"] is True
        assert c.undo(rec["ranking_id"])["undone"] == rec["ranking_id"]
        with pytest.raises(APIError) as e:
            c.undo()
        assert e.value.status == 409
        n = 0
        while (t := c.next_task()) is not None:
            c.submit(t, t["order"])
            n += 1
        assert n == 15
        with pytest.raises(APIError) as e:
            LabellerClient.sign_in(base + "/s/wrong")
        assert e.value.status == 403
    finally:
        stop()
    conn = connect(study.db)
    assert conn.execute("SELECT count(*) FROM rankings WHERE undone_at IS NULL").fetchone()[0] == 15


def test_stop_closes_the_port_and_is_idempotent(study):
    import requests

    base, stop = serve_in_thread(make_app(study.db, study.instance))
    keep_alive = requests.Session()
    assert keep_alive.get(base + "/admin/login", timeout=5).status_code == 200
    t0 = time.monotonic()
    stop()
    stop()
    assert time.monotonic() - t0 < 5
    with pytest.raises(requests.ConnectionError):
        requests.get(base + "/", timeout=2)
    with pytest.raises(requests.ConnectionError):  # the open keep-alive connection was closed too
        keep_alive.get(base + "/", timeout=2)


def _start_serve(db: Path | None, instance: Path | None, *extra: str) -> tuple[subprocess.Popen, str]:
    where = ["--db", str(db), "--instance", str(instance)] if db else []
    proc = subprocess.Popen(
        [sys.executable, "-m", "graspkit", "label", "serve", *where, "--port", "0", *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.monotonic() + 30
    proc.lines = []
    for line in proc.stdout:
        proc.lines.append(line)
        m = re.search(r"^labelling app on (http://127\.0\.0\.1:\d+)/", line)
        if m:
            return proc, m.group(1)
        if time.monotonic() > deadline:
            break
    proc.kill()
    raise AssertionError("server did not start")


@pytest.mark.slow
def test_server_killed_mid_study_loses_no_acknowledged_ranking(study):
    """SIGKILL the `graspkit label serve` process: whatever it acknowledged is on disk."""
    proc, base = _start_serve(study.db, study.instance)
    try:
        link = add_labeller(study.db, "Eve", base)
        c = LabellerClient.sign_in(link)
        acked = {}
        for _ in range(6):
            t = c.next_task()
            acked[c.submit(t, [1, 2, 3, 4, 0])["ranking_id"]] = t["image_id"]
        pending = c.next_task()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    proc, base2 = _start_serve(study.db, study.instance)
    try:
        c.base_url = base2  # same cookie jar: the session survives the restart
        assert c.refresh_session()["progress"]["done"] == 6
        assert c.next_task()["image_id"] == pending["image_id"]
        assert c.submit(pending, [0, 1, 2, 3, 4])["duplicate"] is False
    finally:
        proc.terminate()
        proc.wait()
    conn = connect(study.db)
    stored = dict(conn.execute("SELECT r.id, i.image_id FROM rankings r JOIN tasks t ON t.id=r.task_pk"
                               " JOIN images i ON i.id=t.image_pk"))
    assert all(stored[k] == v for k, v in acked.items()) and len(stored) == 7


def test_cli_init_add_export(tmp_path, helpers, capsys):
    photos = tmp_path / "photos"
    helpers.write_photos(photos, 3)
    (photos / "broken.jpg").write_bytes(b"nope")
    db = tmp_path / "study" / "labels.sqlite"
    assert main(["label", "init", "--db", str(db), "--images", str(photos)]) == 0
    out = capsys.readouterr().out
    assert "imported 3 new photo(s)" in out and "broken.jpg" in out
    pw = re.search(r"admin password .*: (\S+)", out).group(1)
    assert (tmp_path / "study" / "labels-instance" / "secrets.json").exists()
    assert pw not in (tmp_path / "study" / "labels-instance" / "secrets.json").read_text()
    assert main(["label", "init", "--db", str(db), "--images", str(photos)]) == 0
    assert "admin password" not in capsys.readouterr().out  # generated once only
    assert main(["label", "add-labeller", "--db", str(db), "Fay", "--base-url", "http://lab.example:9000"]) == 0
    link = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.fullmatch(r"http://lab\.example:9000/s/[\w-]{20,}", link)
    conn = connect(db)
    token = link.rsplit("/", 1)[1]
    assert token not in str([tuple(r) for r in conn.execute("SELECT * FROM labellers")])
    assert main(["label", "export", "--db", str(db), "--out", str(tmp_path / "r.parquet")]) == 0
    assert "wrote 0 ranking(s)" in capsys.readouterr().out
    assert main(["label", "add-labeller", "--db", str(tmp_path / "missing.sqlite"), "X"]) == 2
    assert "label init" in capsys.readouterr().err
    assert main(["label", "serve", "--demo", str(tmp_path / "no_demo")]) == 2
    assert "graspkit demo" in capsys.readouterr().err


def test_serve_demo_serves_the_demo_database(tmp_path, helpers):
    demo = tmp_path / "demo_out"
    helpers.make_study(demo, n_photos=2)  # what `graspkit demo` leaves: <out>/labels.sqlite
    proc, base = _start_serve(None, None, "--demo", str(demo), "--admin-password", "demo-admin-pw")
    try:
        line = proc.stdout.readline()
        assert line.startswith("try it as a labeller: " + base + "/s/"), line
        c = LabellerClient.sign_in(line.split(": ", 1)[1].strip())
        assert c.info["name"] == "Demo Visitor" and c.next_task()["image_id"].startswith("photo_")
    finally:
        proc.terminate()
        proc.wait()
