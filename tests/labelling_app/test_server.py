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
from labelling_app.study import list_labellers, make_app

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


def _start_serve(db: Path | None, instance: Path | None, *extra: str, env: dict | None = None
                 ) -> tuple[subprocess.Popen, str]:
    where = ["--db", str(db), "--instance", str(instance)] if db else []
    proc = subprocess.Popen(
        [sys.executable, "-m", "graspkit", "label", "serve", *where, "--port", "0", *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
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
    instance = tmp_path / "study" / "labels-instance"
    pw_file = instance / "admin-password.txt"
    assert f"written to {pw_file} (mode 600" in out
    pw = pw_file.read_text().strip()
    assert len(pw) >= 12 and pw not in out  # generated, written once, never printed
    assert oct(pw_file.stat().st_mode & 0o777) == "0o600"
    assert oct((instance / "secrets.json").stat().st_mode & 0o777) == "0o600"
    assert oct(instance.stat().st_mode & 0o777) == "0o700" and oct(db.stat().st_mode & 0o777) == "0o600"
    assert pw not in (instance / "secrets.json").read_text()
    assert main(["label", "init", "--db", str(db), "--images", str(photos)]) == 0
    assert "admin password" not in capsys.readouterr().out  # generated once only
    assert pw_file.read_text().strip() == pw
    assert main(["label", "add-labeller", "--db", str(db), "Fay", "--base-url", "http://lab.example:9000"]) == 0
    out = capsys.readouterr().out
    link = out.strip().splitlines()[-1]
    assert "added Fay (id fay)" in out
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


def test_cli_add_labeller_never_merges_names_and_reissue_is_explicit(tmp_path, helpers, capsys):
    study = helpers.make_study(tmp_path, n_photos=2)
    db = str(study.db)
    links = {}
    for name in ("Zoë", "Zo", "日本", "Ann Lee"):
        assert main(["label", "add-labeller", "--db", db, name]) == 0, capsys.readouterr().err
        links[name] = capsys.readouterr().out.strip().splitlines()[-1]
    ids = {r["name"]: r["labeller_id"] for r in list_labellers(db)}
    assert ids == {"Zoë": "zoë", "Zo": "zo", "日本": "日本", "Ann Lee": "ann-lee"}
    # the same name (up to case and spacing) is refused, and says how to reissue
    assert main(["label", "add-labeller", "--db", db, "ann  LEE"]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--reissue" in err
    assert main(["label", "add-labeller", "--db", db, "Nobody", "--reissue"]) == 2
    assert "no labeller is named" in capsys.readouterr().err
    assert main(["label", "add-labeller", "--db", db, "ann-lee", "--reissue"]) == 0  # by id
    out = capsys.readouterr().out
    assert "new link for Ann Lee (id ann-lee)" in out
    new_ann = out.strip().splitlines()[-1]
    assert main(["label", "list-labellers", "--db", db]) == 0
    assert "zoë\tZoë\t0 of 2" in capsys.readouterr().out
    app = make_app(study.db, study.instance)
    base, stop = serve_in_thread(app)
    try:
        def who(link):
            return LabellerClient.sign_in(link.replace("http://127.0.0.1:8000", base)).info["name"]

        assert who(links["Zoë"]) == "Zoë" and who(links["Zo"]) == "Zo" and who(links["日本"]) == "日本"
        assert who(new_ann) == "Ann Lee"
        with pytest.raises(APIError) as e:
            who(links["Ann Lee"])  # the reissued link voided the old one
        assert e.value.status == 403
    finally:
        stop()


def test_cli_admin_password_never_from_argv(tmp_path, helpers, capsys, monkeypatch):
    study = helpers.make_study(tmp_path, n_photos=1)
    where = ["--db", str(study.db), "--instance", str(study.instance)]
    assert main(["label", "init", *where, "--admin-password", "hunter2hunter2"]) == 2
    err = capsys.readouterr().err
    for alternative in ("--admin-password-file", "--admin-password-prompt", "GRASPKIT_ADMIN_PASSWORD"):
        assert alternative in err
    assert main(["label", "serve", *where, "--admin-password", "hunter2hunter2"]) == 2
    pw_file = tmp_path / "pw.txt"
    pw_file.write_text("from-a-file-123\n")
    assert main(["label", "init", *where, "--admin-password-file", str(pw_file)]) == 0
    assert "admin password set" in capsys.readouterr().out

    from labelling_app.instance_secrets import check_admin_password, load_or_create

    assert check_admin_password(load_or_create(study.instance)[0]["admin_password_hash"], "from-a-file-123")
    monkeypatch.setenv("GRASPKIT_ADMIN_PASSWORD", "from-the-env-456")
    assert main(["label", "init", *where]) == 0
    assert check_admin_password(load_or_create(study.instance)[0]["admin_password_hash"], "from-the-env-456")
    monkeypatch.setenv("GRASPKIT_ADMIN_PASSWORD", "short")
    assert main(["label", "init", *where]) == 2
    assert "at least 8" in capsys.readouterr().err
    monkeypatch.delenv("GRASPKIT_ADMIN_PASSWORD")
    assert main(["label", "init", *where, "--admin-password-file", str(tmp_path / "nope.txt")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_admin_password_prompt_asks_twice(monkeypatch):
    from labelling_app.instance_secrets import admin_password_from

    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    answers = iter(["typed-password-1", "typed-password-1"])
    assert admin_password_from(prompt=True, ask=lambda _p: next(answers), environ={}) == "typed-password-1"
    answers = iter(["typed-password-1", "typed-password-2"])
    with pytest.raises(ValueError, match="differ"):
        admin_password_from(prompt=True, ask=lambda _p: next(answers), environ={})
    monkeypatch.setattr("sys.stdin.isatty", lambda: False)
    with pytest.raises(ValueError, match="needs a terminal"):
        admin_password_from(prompt=True, environ={})


def test_serve_demo_serves_the_demo_database(tmp_path, helpers):
    demo = tmp_path / "demo_out"
    helpers.make_study(demo, n_photos=2)  # what `graspkit demo` leaves: <out>/labels.sqlite
    proc, base = _start_serve(None, None, "--demo", str(demo), env={"GRASPKIT_ADMIN_PASSWORD": "demo-admin-pw"})
    try:
        line = proc.stdout.readline()
        assert line.startswith("try it as a labeller: " + base + "/s/"), line
        c = LabellerClient.sign_in(line.split(": ", 1)[1].strip())
        assert c.info["name"] == "Demo Visitor" and c.next_task()["image_id"].startswith("photo_")
    finally:
        proc.terminate()
        proc.wait()
