"""Importing photos from recorded trial files and from folders."""

from __future__ import annotations

from dataset.ids import CaptureKey
from labelling_app.db import connect
from labelling_app.importer import import_images
from labelling_app.study import init_study


def _images(db):
    conn = connect(db)
    try:
        return {r["image_id"]: dict(r) for r in conn.execute("SELECT * FROM images")}
    finally:
        conn.close()


def test_import_from_recorded_sessions(tmp_path, helpers):
    root = tmp_path / "sessions"
    keys = [CaptureKey("S1", "mug", "h090_v000", 0), CaptureKey("S1", "ball", "h000_v000", 1),
            CaptureKey("S2", "mug", "h090_v000", 0)]
    for i, k in enumerate(keys):
        helpers.write_trial_mcap(root / k.session_id / f"{k.file_stem}.mcap", k, helpers.jpeg(i), helpers.jpeg(10 + i))
    bad = CaptureKey("S1", "box", "h000_v000", 0)
    helpers.write_trial_mcap(root / "S1" / f"{bad.file_stem}.mcap", bad, b"\xff\xd8\xffbroken", helpers.jpeg(99))
    (root / "S1" / "garbage.mcap").write_bytes(b"this is not mcap")
    hand_only = CaptureKey("S1", "cup", "h000_v000", 0)
    helpers.write_trial_mcap(root / "S1" / f"{hand_only.file_stem}.mcap", hand_only, None, helpers.jpeg(7))
    db = tmp_path / "labels.sqlite"
    init_study(db, instance_path=tmp_path / "inst")
    report = import_images(db, root)
    assert sorted(report.added) == sorted(k.image_id("eye") for k in keys)
    reasons = dict(report.skipped)
    assert len(report.skipped) == 3
    assert any("garbage.mcap" in w for w in reasons) and any("box" in w and "eye/still" in w for w in reasons)
    assert reasons[str(root / "S1" / f"{hand_only.file_stem}.mcap")].startswith("no /eye/still")
    assert any("not a readable image" in why for why in reasons.values())
    imgs = _images(db)
    eye = keys[0].image_id("eye")
    assert imgs[eye]["capture_id"] == keys[0].capture_id
    assert imgs[eye]["hand_image_id"] == keys[0].image_id("hand")
    conn = connect(db)
    stored = conn.execute("SELECT d.bytes FROM image_data d JOIN images i ON i.id=d.image_pk WHERE i.image_id=?",
                          (eye,)).fetchone()[0]
    assert bytes(stored) == helpers.jpeg(0)  # the eye view, byte for byte
    again = import_images(db, root)
    assert again.added == [] and sorted(again.unchanged) == sorted(report.added) and again.total == 3


def test_import_folder_sanitises_ids_uses_manifest_and_never_replaces(tmp_path, helpers):
    import cv2
    import numpy as np

    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "Mug photo (1).jpg").write_bytes(helpers.jpeg(1))
    (folder / "b.png").write_bytes(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    (folder / "c.bmp").write_bytes(cv2.imencode(".bmp", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    (folder / "empty.jpg").write_bytes(b"")
    (folder / "notes.txt").write_text("hello")
    (folder / "manifest.csv").write_text("file,image_id,capture_id,hand_image_id\n"
                                         "b.png,S1--cup--h000_v000--t000--eye,S1--cup--h000_v000--t000,"
                                         "S1--cup--h000_v000--t000--hand\n")
    db = tmp_path / "labels.sqlite"
    init_study(db, instance_path=tmp_path / "inst")
    report = import_images(db, folder)
    assert sorted(report.added) == ["Mug_photo_1", "S1--cup--h000_v000--t000--eye", "c"]
    why = {p.rsplit("/", 1)[-1]: w for p, w in report.skipped}
    assert why["empty.jpg"] == "empty file" and "not an image file" in why["notes.txt"]
    imgs = _images(db)
    assert imgs["c"]["mime"] == "image/png"  # BMP re-encoded for browsers
    assert imgs["S1--cup--h000_v000--t000--eye"]["capture_id"] == "S1--cup--h000_v000--t000"
    # a different photo under a stored id is refused and the stored one kept
    (folder / "Mug photo (1).jpg").write_bytes(helpers.jpeg(2))
    report2 = import_images(db, folder)
    assert any("already stored" in w for _, w in report2.skipped)
    assert _images(db)["Mug_photo_1"]["sha256"] == imgs["Mug_photo_1"]["sha256"]
    assert "skipped" in report2.summary()


def test_import_into_missing_study_says_what_to_do(tmp_path, helpers):
    import pytest

    helpers.write_photos(tmp_path / "p", 1)
    with pytest.raises(FileNotFoundError, match="label init"):
        import_images(tmp_path / "none.sqlite", tmp_path / "p")
