"""The HTTP surface through Flask's test client: every 4xx stores nothing."""

from __future__ import annotations

import json

import pytest

from labelling_app import create_app
from labelling_app.db import connect


def _rankings(db) -> int:
    conn = connect(db)
    try:
        return conn.execute("SELECT count(*) FROM rankings").fetchone()[0]
    finally:
        conn.close()


@pytest.mark.parametrize(
    "body, status, words",
    [
        ("{not json", 400, "JSON object"),
        ("[1, 2]", 400, "JSON object"),
        ({"ranking": [0, 1, 2, 3, 4]}, 400, "task_key"),
        ({"ranking": [0, 1, 2, 3]}, 422, "5 grasps"),
        ({"ranking": [0, 1, 1, 3, 4]}, 422, "repeats grasp"),
        ({"ranking": [0, 1, 2, 3, 5]}, 422, "out of range"),
        ({"ranking": ["a", "b", "c", "d", "e"]}, 422, "grasp indices"),
        ({"ranking": [True, False, 2, 3, 4]}, 422, "grasp indices"),
        ({"ranking": None}, 422, "grasp indices"),
        ({"image_id": "no_such_photo"}, 404, "no image"),
        ({"image_id": "OTHER"}, 400, "not the photo of this task"),
        ({"task_key": "made-up-key"}, 409, "unknown or stale"),
        ({"unsure": "yes"}, 422, "unsure"),
        ({"client_time_s": -1}, 422, "client_time_s"),
        ({"client_time_s": "5"}, 422, "client_time_s"),
        ({"client_time_s": True}, 422, "client_time_s"),
        ({"client_time_s": 1e12}, 422, "client_time_s"),
    ],
)
def test_bad_submissions_get_4xx_and_store_nothing(labeller, study, body, status, words):
    t = labeller.next()
    if isinstance(body, str):
        r = labeller.post("/api/submit", data=body, content_type="application/json")
    else:
        other = "photo_000" if t["image_id"] != "photo_000" else "photo_001"
        full = {"task_key": t["task_key"], "image_id": t["image_id"], "ranking": [0, 1, 2, 3, 4], **body}
        if full["image_id"] == "OTHER":
            full["image_id"] = other
        if "task_key" not in body and body.get("ranking") == [0, 1, 2, 3, 4]:
            del full["task_key"]
        r = labeller.post("/api/submit", full)
    assert r.status_code == status, r.get_json()
    assert words in r.get_json()["message"]
    assert _rankings(study.db) == 0


def test_task_of_another_labeller_is_forbidden(make_labeller, study):
    a, b = make_labeller("A"), make_labeller("B")
    ta = a.next()
    r = b.submit(ta, [0, 1, 2, 3, 4])
    assert r.status_code == 403 and "not assigned to you" in r.get_json()["message"]
    assert b.post("/api/tasks/reorder", {"task_key": ta["task_key"], "order": [0, 1, 2, 3, 4]}).status_code == 403
    assert a.submit(ta).status_code == 201
    assert b.post("/api/undo", {}).status_code == 409  # B has nothing to undo; A's ranking stays
    assert _rankings(study.db) == 1


def test_oversized_body_is_rejected(labeller, study):
    t = labeller.next()
    big = {"task_key": t["task_key"], "image_id": t["image_id"], "ranking": [0, 1, 2, 3, 4], "pad": "x" * 100_000}
    r = labeller.post("/api/submit", big)
    assert r.status_code == 413
    assert _rankings(study.db) == 0


def test_csrf_is_required_on_every_post(labeller, study):
    t = labeller.next()
    body = {"task_key": t["task_key"], "image_id": t["image_id"], "ranking": [0, 1, 2, 3, 4]}
    assert labeller.client.post("/api/submit", json=body).status_code == 403
    assert labeller.client.post("/api/submit", json=body, headers={"X-CSRF-Token": "wrong"}).status_code == 403
    assert labeller.client.post("/logout", data={}).status_code == 403
    assert labeller.client.post("/admin/login", data={"password": "x"}).status_code == 403
    assert _rankings(study.db) == 0
    assert labeller.post("/api/submit", body).status_code == 201


def test_not_signed_in_and_stale_links(app, study, helpers):
    anon = app.test_client()
    assert anon.get("/api/session").status_code == 401
    assert anon.post("/api/tasks/next", json={}).status_code == 401
    assert anon.get("/label").status_code == 401
    assert anon.get("/s/not-a-token").status_code == 403
    lab = helpers.Labeller(app, "Bo")
    assert lab.next() is not None
    new = helpers.new_token(study.db, "Bo", reissue=True)  # a new link voids the old one and its sessions
    r = lab.post("/api/tasks/next")
    assert r.status_code == 401 and "replaced" in r.get_json()["message"]
    assert app.test_client().get(f"/s/{lab.token}").status_code == 403
    assert app.test_client().get(f"/s/{new}").status_code == 302


def test_images_only_for_signed_in_labellers(labeller, app, study):
    t = labeller.next()
    r = labeller.client.get(t["image_url"])
    assert r.status_code == 200 and r.mimetype == "image/jpeg"
    assert r.data == (study.photos / f"{t['image_id']}.jpg").read_bytes()
    assert labeller.client.get("/api/images/nope").status_code == 404
    assert app.test_client().get(t["image_url"]).status_code == 401


def test_output_is_escaped(app, helpers):
    lab = helpers.Labeller(app, "<script>alert(1)</script> Eve")
    html = lab.client.get("/label").get_data(as_text=True)
    assert "<script>alert(1)" not in html and "&lt;script&gt;alert(1)&lt;/script&gt; Eve" in html
    assert "Content-Security-Policy" in lab.client.get("/label").headers


def test_labeller_page_has_cards_script_and_vendored_sortable(labeller):
    html = labeller.client.get("/label").get_data(as_text=True)
    assert 'id="cards"' in html and "vendor/Sortable.min.js" in html and 'name="csrf-token"' in html
    js = labeller.client.get("/static/vendor/Sortable.min.js")
    assert js.status_code == 200 and b"Sortable" in js.data
    for g in labeller.session["grasps"]:
        svg = labeller.client.get(g["icon"])
        assert svg.status_code == 200 and b"<svg" in svg.data and not g["icon"].endswith("generic.svg")


def _admin(app, password="correct horse battery", remote_addr=None):
    c = app.test_client()
    if remote_addr:
        c.environ_base["REMOTE_ADDR"] = remote_addr
    page = c.get("/admin/login").get_data(as_text=True)
    token = page.split('name="csrf_token" value="')[1].split('"')[0]
    r = c.post("/admin/login", data={"password": password, "csrf_token": token})
    return c, r


def test_admin_needs_its_password(app, labeller):
    assert app.test_client().get("/admin/").status_code == 302
    _c, r = _admin(app, "wrong password")
    assert r.status_code == 401
    c, r = _admin(app)
    assert r.status_code == 302
    assert labeller.client.get("/admin/").status_code == 302  # a labeller session is not an admin


def test_admin_password_guessing_is_throttled_per_address(study):
    app = create_app({"TESTING": True, "DATABASE": str(study.db), "INSTANCE_PATH": str(study.instance),
                      "ADMIN_LOGIN_MAX_FAILURES": 3})
    for _ in range(3):
        assert _admin(app, "guess")[1].status_code == 401
    _c, r = _admin(app)  # even the right password waits while the address is locked out
    assert r.status_code == 429 and 0 < int(r.headers["Retry-After"]) <= 15 * 60
    assert "Too many wrong passwords" in r.get_data(as_text=True)
    assert app.test_client().get("/admin/").status_code == 302
    # another address is not affected, and its success clears only its own record
    c, r = _admin(app, remote_addr="10.0.0.7")
    assert r.status_code == 302
    assert c.get("/admin/").status_code == 200
    assert _admin(app)[1].status_code == 429


def test_admin_page_shows_progress_agreement_and_suspicious(app, make_labeller, study):
    from dataset.agreement import kendalls_w

    labs = [make_labeller(n) for n in ("Ann", "Bob", "Cy")]
    given = {"Ann": [0, 1, 2, 3, 4], "Bob": [0, 1, 2, 4, 3], "Cy": [1, 0, 2, 3, 4]}
    by_image: dict[str, dict] = {}  # first showing per labeller (a repeat comes later)
    for lab, name in zip(labs, given, strict=True):
        for i in range(5):
            t = lab.next()
            r = given[name] if i < 4 else t["initial_order"]  # the last one: unchanged, flagged
            lab.submit(t, r)
            by_image.setdefault(t["image_id"], {}).setdefault(name, r)
    c, _ = _admin(app)
    html = c.get("/admin/").get_data(as_text=True)
    for name in given:
        assert name in html
    import re

    assert len(re.findall(r"</progress> 5 of 15<", html)) == 3, html  # 12 photos + 3 repeats each
    assert "unchanged from the initial card order" in html
    for rs in by_image.values():
        if len(rs) >= 2:
            assert f"<td>{kendalls_w(list(rs.values())):.2f}</td>" in html
    assert "fast (" in html  # test-client submissions take milliseconds


def test_export_parquet_and_csv(labeller, study, tmp_path):
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from labelling_app import export_rankings

    submitted = []
    for i in range(3):
        t = labeller.next()
        r = [4, 3, 2, 1, 0] if i != 1 else [1, 0, 2, 3, 4]
        labeller.submit(t, r, unsure=(i == 2))
        submitted.append((t, r))
    labeller.post("/api/undo", {})  # the last one is withdrawn: not exported
    n = export_rankings(study.db, tmp_path / "r.parquet")
    assert n == 2
    table = pq.read_table(tmp_path / "r.parquet")
    assert table.schema.field("ranking").type == pa.list_(pa.int8())
    tax = json.loads(table.schema.metadata[b"graspkit.taxonomy"])
    assert [g["id"] for g in tax["grasps"]][0] == "open_palm"
    df = table.to_pandas().set_index("image_id")
    for t, r in submitted[:2]:
        row = df.loc[t["image_id"]]
        assert list(row["ranking"]) == r and list(row["initial_order"]) == t["initial_order"]
        assert row["labeller_id"] == "ann-lee" and not row["is_repeat"] and not row["unsure"]
        assert row["time_spent_s"] >= 0 and row["submitted_at"] >= row["started_at"]
    assert export_rankings(study.db, tmp_path / "r.csv") == 2
    csv = pd.read_csv(tmp_path / "r.csv")
    assert sorted(json.loads(x) for x in csv["ranking"]) == sorted(r for _, r in submitted[:2])
    assert set(csv.columns) >= {"image_id", "capture_id", "hand_image_id", "labeller_id", "ranking",
                                "initial_order", "started_at", "submitted_at", "time_spent_s",
                                "is_repeat", "unsure"}
    with pytest.raises(ValueError, match="parquet or .csv"):
        export_rankings(study.db, tmp_path / "r.xlsx")


def test_csv_export_carries_its_taxonomy_for_the_dataset_build(tmp_path, labeller, study):
    """A CSV has no schema metadata: the taxonomy is written beside it and the build's reader
    checks it, so a CSV read against another grasp list fails instead of mislabelling."""
    from dataset.labels import load_rankings
    from dataset.taxonomy import Taxonomy
    from labelling_app import export_rankings

    t = labeller.next()
    labeller.submit(t, [4, 3, 2, 1, 0])
    export_rankings(study.db, tmp_path / "r.csv")
    side = tmp_path / "r.taxonomy.json"
    assert Taxonomy.load(side) == Taxonomy.default()
    labels = load_rankings(tmp_path / "r.csv")
    assert labels.n_rows == 1 and labels.taxonomy == Taxonomy.default()
    reordered = Taxonomy.from_ids(list(reversed(Taxonomy.default().ids)))
    with pytest.raises(ValueError, match="taxonomy|grasp"):
        load_rankings(tmp_path / "r.csv", taxonomy=reordered)
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_csv_export_neutralises_formulas(tmp_path, helpers, app):
    """Manifest values a spreadsheet would run (=HYPERLINK, +, -, @, tab) are text in CSV."""
    import pandas as pd

    from labelling_app import export_rankings, import_images
    from labelling_app.study import init_study

    photos = tmp_path / "evil"
    helpers.write_photos(photos, 1)
    (photos / "manifest.csv").write_text(
        "file,image_id,capture_id,hand_image_id\n"
        'photo_000.jpg,mug,"=HYPERLINK(""http://evil.example"",""x"")",@SUM(A1)\n')
    db = tmp_path / "evil.sqlite"
    init_study(db, instance_path=tmp_path / "evil-inst", admin_password="correct horse battery")
    assert import_images(db, photos).added == ["mug"]
    evil_app = create_app({"TESTING": True, "DATABASE": str(db), "INSTANCE_PATH": str(tmp_path / "evil-inst")})
    lab = helpers.Labeller(evil_app, "@admin")
    lab.submit(lab.next(), [0, 1, 2, 3, 4])
    export_rankings(db, tmp_path / "r.csv")
    row = pd.read_csv(tmp_path / "r.csv", dtype=str).iloc[0]
    assert row["image_id"] == "mug" and row["hand_image_id"] == "'@SUM(A1)"
    assert row["capture_id"] == "'=HYPERLINK(\"http://evil.example\",\"x\")"
    assert row["labeller_id"] == "admin" and row["ranking"] == "[0, 1, 2, 3, 4]"
    export_rankings(db, tmp_path / "r.parquet")  # Parquet keeps the values exactly
    assert pd.read_parquet(tmp_path / "r.parquet").iloc[0]["capture_id"].startswith("=HYPERLINK")


def test_admin_page_shows_a_full_tie_as_a_tie(app, make_labeller):
    a, b = make_labeller("Ann"), make_labeller("Bob")
    ta = a.next()
    tb = b.next()
    while tb["image_id"] != ta["image_id"]:  # Bob ranks Ann's photo, in the reverse order
        b.submit(tb, tb["order"])
        tb = b.next()
    a.submit(ta, [0, 1, 2, 3, 4])
    b.submit(tb, [4, 3, 2, 1, 0])
    c, _ = _admin(app)
    html = c.get("/admin/").get_data(as_text=True)
    row = html.split(f"<code>{ta['image_id']}</code>")[1].split("</tr>")[0]
    assert "all tied" in row and "›" not in row


@pytest.mark.parametrize("cell, out", [("=1+1", "'=1+1"), ("+1", "'+1"), ("-1", "'-1"), ("@x", "'@x"),
                                       ("\tx", "'\tx"), ("\rx", "'\rx"), ("ok=1", "ok=1"), ("", ""), (None, None)])
def test_neutralise_cell(cell, out):
    from labelling_app.export import neutralise_cell

    assert neutralise_cell(cell) == out


def test_the_pages_own_time_is_kept_and_used_by_the_admin_page(app, labeller, study, tmp_path):
    """client_time_s (the page's measure) is stored and exported beside the server's
    interval, and the admin page's timing flags use it: 7 s on the page is not "fast"."""
    import pandas as pd

    from labelling_app import export_rankings

    t = labeller.next()
    assert labeller.submit(t, client_time_s=7.25).status_code == 201
    assert labeller.submit(t, client_time_s=7.25).status_code == 200  # a retry: the same receipt
    t2 = labeller.next()
    assert labeller.submit(t2).status_code == 201  # a client that sends no time
    export_rankings(study.db, tmp_path / "r.parquet")
    df = pd.read_parquet(tmp_path / "r.parquet").set_index("image_id")
    first, second = df.loc[t["image_id"]], df.loc[t2["image_id"]]
    assert first["client_time_s"] == 7.25 and first["time_spent_s"] == 7.25 and first["server_time_s"] < 7
    assert pd.isna(second["client_time_s"]) and second["time_spent_s"] == second["server_time_s"]
    c, _ = _admin(app)
    html = c.get("/admin/").get_data(as_text=True)
    assert html.count("fast (") == 1  # only the untimed one, at test-client speed


def test_admin_photo_route_thumbnails_and_sorting(app, make_labeller, study):
    import cv2
    import numpy as np

    labs = [make_labeller(n) for n in ("Ann", "Bob", "Cy")]
    for k, lab in enumerate(labs):
        while (t := lab.next()) is not None:
            agree = t["image_id"] < "photo_006"
            lab.submit(t, [0, 1, 2, 3, 4] if agree else [[0, 1, 2, 3, 4], [4, 3, 2, 1, 0], [2, 0, 4, 1, 3]][k])
    anon = app.test_client()
    assert anon.get("/admin/images/photo_000").status_code == 302
    assert labs[0].client.get("/admin/images/photo_000").status_code == 302  # labellers are not admins
    c, _ = _admin(app)
    full = c.get("/admin/images/photo_000")
    thumb = c.get("/admin/images/photo_000?thumb=1")
    assert full.status_code == 200 and thumb.status_code == 200 and thumb.mimetype == "image/jpeg"
    img = cv2.imdecode(np.frombuffer(thumb.data, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[1] <= 160 and img.shape[0] <= 120 and len(thumb.data) < len(full.data)
    assert c.get("/admin/images/no_such_photo").status_code == 404
    html = c.get("/admin/").get_data(as_text=True)
    assert html.count('loading="lazy"') == 12 and "/admin/images/photo_000?thumb=1" in html
    import re

    def order(page):
        return re.findall(r'<tr data-image="([^"]+)"', page)

    assert order(html) == sorted(order(html))
    least = order(c.get("/admin/?sort=agreement").get_data(as_text=True))
    assert least[:6] == [f"photo_{i:03d}" for i in range(6, 12)]
    assert order(c.get("/admin/?sort=bogus").get_data(as_text=True)) == sorted(least)
