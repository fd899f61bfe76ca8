"""Every bad input: reported with a reason, left out, counted in info.json; the build goes on."""

from __future__ import annotations

import csv
import json
import shutil

import cv2
import numpy as np
import pandas as pd
import pytest

from dataset.build import BuildConfig, build_dataset
from dataset.ids import CaptureKey
from dataset.taxonomy import Taxonomy
from dataset.validate import validate_dataset

from .conftest import (
    SESSION,
    make_manifest_study,
    render_jpeg,
    write_rankings_parquet,
    write_trial_mcap,
)


def info_of(out):
    return json.loads((out / "meta" / "info.json").read_text())


def add_manifest_row(study, key: CaptureKey, rel: str) -> None:
    with open(study.root / "manifest.csv", "a", newline="") as f:
        csv.writer(f).writerow([rel, key.session_id, key.object_id, key.orientation, key.trial])


def add_rankings(study, keys) -> None:
    df = pd.read_csv(study.rankings, dtype=str)
    extra = [
        {"image_id": k.image_id("eye"), "capture_id": k.capture_id, "labeller_id": "L01", "ranking": "0 1 2 3 4"}
        for k in keys
    ]
    pd.concat([df, pd.DataFrame(extra)]).to_csv(study.rankings, index=False)


def test_missing_rankings_file(tmp_path):
    study = make_manifest_study(tmp_path, n_objects=1)
    cfg = BuildConfig(study.root, tmp_path / "nope.parquet", tmp_path / "out", copies=1, workers=1)
    with pytest.raises(FileNotFoundError, match="graspkit label export"):
        build_dataset(cfg, progress=False)
    assert not (tmp_path / "out").exists()


def test_missing_sessions_root(tmp_path):
    study = make_manifest_study(tmp_path, n_objects=1)
    cfg = BuildConfig(tmp_path / "nowhere", study.rankings, tmp_path / "out", copies=1, workers=1)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        build_dataset(cfg, progress=False)


def test_bad_items_are_left_out_and_counted(tmp_path):
    study = make_manifest_study(tmp_path, n_objects=3)
    good = len(study.keys)
    img = study.root / "img"
    # unreadable: bytes that are no image, and a file that is not there
    (img / "garbage.jpg").write_bytes(b"this is not a jpeg")
    k_garbage = CaptureKey("S2", "garbage_obj", "h000_v000")
    add_manifest_row(study, k_garbage, "img/garbage.jpg")
    k_missing = CaptureKey("S2", "missing_obj", "h000_v000")
    add_manifest_row(study, k_missing, "img/not_there.jpg")
    # flagged mask: a photo that is all object (bright to every border), nothing to cut out
    rng = np.random.default_rng(0)
    flat = np.clip(rng.normal(200, 3, (360, 480, 3)), 0, 255).astype(np.uint8)
    cv2.imwrite(str(img / "flat.jpg"), flat)
    k_flat = CaptureKey("S2", "flat_obj", "h000_v000")
    add_manifest_row(study, k_flat, "img/flat.jpg")
    # a photo nobody ranked
    shutil.copy(img / f"{study.keys[0].file_stem}.jpg", img / "unranked.jpg")
    k_unranked = CaptureKey("S2", "unranked_obj", "h000_v000")
    add_manifest_row(study, k_unranked, "img/unranked.jpg")
    # a manifest row with an id that cannot be one
    with open(study.root / "manifest.csv", "a", newline="") as f:
        csv.writer(f).writerow(["img/x.jpg", "S2", "bad.id", "h000_v000", 0])
    # rankings: for the bad photos, for an image that does not exist, and one invalid row
    k_ghost = CaptureKey("S2", "ghost", "h000_v000")
    add_rankings(study, [k_garbage, k_missing, k_flat, k_ghost])
    df = pd.read_csv(study.rankings, dtype=str)
    bad_row = {**df.iloc[0].to_dict(), "labeller_id": "L99", "ranking": "0 0 1 2 3"}
    pd.concat([df, pd.DataFrame([bad_row])]).to_csv(study.rankings, index=False)

    cfg = BuildConfig(study.root, study.rankings, tmp_path / "out", copies=2, size=64, workers=2, shard_rows=2)
    report = build_dataset(cfg, progress=False)
    assert report.sources_used == good and report.rows == 2 * good
    kinds = {s["item"]: s["kind"] for s in report.skipped}
    assert kinds[k_garbage.image_id("hand")] == "unreadable_image"
    assert kinds[k_missing.image_id("hand")] == "unreadable_image"
    assert kinds[k_flat.image_id("hand")] == "flagged_mask"
    assert kinds[k_unranked.image_id("hand")] == "no_rankings"
    assert report.skipped_counts == {
        "bad_manifest_row": 1,
        "flagged_mask": 1,
        "invalid_ranking": 1,
        "no_rankings": 1,
        "unreadable_image": 2,
    }
    reasons = {s["item"]: s["reason"] for s in report.skipped}
    assert "hand-made mask" in reasons[k_flat.image_id("hand")]
    assert "not a decodable image" in reasons[k_garbage.image_id("hand")]
    assert "label it" in reasons[k_unranked.image_id("hand")]
    info = info_of(cfg.out)
    assert info["skipped_counts"] == report.skipped_counts
    assert info["rankings_without_source"] == [k_ghost.capture_id]
    assert info["counts"]["rankings_without_source"] == 1
    assert info["counts"]["sources_skipped"] == 5  # the ranking row is not a photo
    assert validate_dataset(cfg.out) == []
    objs = set(pd.read_parquet(sorted((cfg.out / "data").glob("*.parquet"))).object_id)
    assert objs == set(study.objects)

    # the flagged mask is drawn for review; a hand-made mask in the override folder brings
    # the photo in on the next run, which rebuilds only the shard that holds it
    iid = k_flat.image_id("hand")
    assert (cfg.out / "meta" / "review" / f"{iid}.overlay.png").is_file()
    overrides = tmp_path / "overrides"
    overrides.mkdir()
    hand_made = np.zeros((360, 480), np.uint8)
    hand_made[100:260, 150:330] = 255
    cv2.imwrite(str(overrides / f"{iid}.png"), hand_made)
    cfg.mask_overrides = overrides
    again = build_dataset(cfg, progress=False)
    assert again.shards_written == 1 and again.shards_reused == report.shards_written - 1
    assert again.sources_used == good + 1
    assert "flagged_mask" not in again.skipped_counts
    assert "flat_obj" in set(pd.read_parquet(sorted((cfg.out / "data").glob("*.parquet"))).object_id)


def test_unreadable_trial_file_and_trial_without_hand_still(tmp_path, mcap_study):
    root = tmp_path / "sessions"
    shutil.copytree(mcap_study.root, root)
    (root / SESSION / "broken--h000_v000--t000.mcap").write_bytes(b"\x89MCAP0\r\n truncated")
    from acquisition.sim.world import make_world

    obj = make_world(1, seed=3)[0]
    k = CaptureKey(SESSION, "eye_only", "h000_v000")
    write_trial_mcap(root / SESSION / f"{k.file_stem}.mcap", k, None, render_jpeg(obj, "h000_v000", "eye"))
    df = pd.read_parquet(mcap_study.rankings)
    extra = pd.DataFrame(
        [{"image_id": k.image_id("eye"), "capture_id": k.capture_id, "labeller_id": "L01", "ranking": [0, 1, 2, 3, 4]}]
    )
    rankings = write_rankings_parquet(pd.concat([df, extra]), tmp_path / "r.parquet")
    cfg = BuildConfig(root, rankings, tmp_path / "out", copies=1, size=64, workers=1)
    report = build_dataset(cfg, progress=False)
    assert report.sources_used == len(mcap_study.keys)
    assert report.skipped_counts == {"unreadable_image": 1, "unreadable_trial_file": 1}
    by_kind = {s["kind"]: s for s in report.skipped}
    assert "broken--h000_v000--t000.mcap" in by_kind["unreadable_trial_file"]["item"]
    assert "no /hand/still" in by_kind["unreadable_image"]["reason"]


def test_wrong_taxonomy(tmp_path, mcap_study):
    df = pd.read_parquet(mcap_study.rankings)
    other = ["a_grip", "b_grip", "c_grip", "d_grip", "e_grip"]
    declared = write_rankings_parquet(df, tmp_path / "declared.parquet", taxonomy_ids=other)
    cfg = BuildConfig(mcap_study.root, declared, tmp_path / "out", copies=1, workers=1, taxonomy=Taxonomy.default())
    with pytest.raises(ValueError, match="taxonomy mismatch"):
        build_dataset(cfg, progress=False)
    # without --taxonomy the file's own list is used, and recorded in info.json
    cfg = BuildConfig(mcap_study.root, declared, tmp_path / "out2", copies=1, size=64, workers=1)
    build_dataset(cfg, progress=False)
    assert [g["id"] for g in info_of(cfg.out)["taxonomy"]["grasps"]] == other
    # rankings of six grasps against the five-grasp default: the whole file is wrong
    six = df.copy()
    six["ranking"] = [list(r) + [5] for r in six["ranking"]]
    p = write_rankings_parquet(six, tmp_path / "six.parquet")
    with pytest.raises(ValueError, match="no ranking fits the taxonomy"):
        build_dataset(BuildConfig(mcap_study.root, p, tmp_path / "out3", copies=1, workers=1), progress=False)
    assert not (tmp_path / "out3").exists()


def test_rankings_file_without_needed_columns(tmp_path, mcap_study):
    p = tmp_path / "r.csv"
    pd.DataFrame({"image": ["x"], "who": ["L1"]}).to_csv(p, index=False)
    with pytest.raises(ValueError, match="capture_id"):
        build_dataset(BuildConfig(mcap_study.root, p, tmp_path / "out", copies=1, workers=1), progress=False)


def test_labelling_app_export_format(tmp_path, mcap_study):
    """Rankings in the labelling app's export schema: repeats are checks, not extra labels."""
    from datetime import datetime, timezone

    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from dataset.rankings_format import RANKINGS_SCHEMA, TAXONOMY_KEY

    df = pd.read_parquet(mcap_study.rankings)
    now = datetime(2026, 1, 1, tzinfo=timezone.utc)
    rows = []
    for r in df.to_dict("records"):
        base = {**r, "hand_image_id": r["capture_id"] + "--hand", "initial_order": [0, 1, 2, 3, 4],
                "started_at": now, "submitted_at": now, "time_spent_s": 3.0, "unsure": False,
                "ranking_grasps": ""}
        rows.append({**base, "is_repeat": False})
        if r["labeller_id"] == "L01":  # the app showed L01 every image again
            rows.append({**base, "ranking": list(reversed(r["ranking"])), "is_repeat": True})
    table = pa.Table.from_pylist(rows, schema=RANKINGS_SCHEMA).replace_schema_metadata(
        {TAXONOMY_KEY: json.dumps(Taxonomy.default().to_dict()).encode()}
    )
    pq.write_table(table, tmp_path / "export.parquet")
    flat = table.drop_columns(["ranking", "initial_order"])
    flat = flat.add_column(4, "ranking", pa.array([json.dumps(r) for r in table["ranking"].to_pylist()]))
    pacsv.write_csv(flat, tmp_path / "export.csv")
    frames = []
    for name in ("export.parquet", "export.csv"):
        cfg = BuildConfig(mcap_study.root, tmp_path / name, tmp_path / f"out_{name}", copies=1, size=64, workers=1)
        report = build_dataset(cfg, progress=False)
        assert report.skipped == [] and report.sources_used == len(mcap_study.keys)
        info = info_of(cfg.out)
        assert info["counts"]["rankings_repeats_ignored"] == len(mcap_study.keys)
        assert info["counts"]["rankings_used"] == len(df)
        frames.append(pd.read_parquet(sorted((cfg.out / "data").glob("*.parquet"))).sort_values("sample_id").reset_index(drop=True))
    got = frames[0].drop_duplicates("source_image_id")
    for _, row in got.iterrows():
        cid = row["source_image_id"].rsplit("--", 1)[0]
        want = df[df.capture_id == cid].sort_values("labeller_id")
        assert [list(r) for r in row["rankings"]] == [list(r) for r in want.ranking]
    pd.testing.assert_series_equal(frames[0]["rankings"].map(str), frames[1]["rankings"].map(str))
