"""`graspkit demo --quick` end to end, as a newcomer runs it, and every artefact checked."""

import json
import subprocess
import sys

import pandas as pd
import pytest
from mcap.reader import make_reader

from acquisition.stills import read_stills
from dataset.validate import validate_dataset

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "graspkit", "demo", "--quick", "--out", str(out)],
        capture_output=True, text=True, timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    return out, proc.stderr


def test_every_trial_file_is_a_readable_indexed_mcap(demo_out):
    out, _ = demo_out
    files = sorted((out / "recordings" / "demo").glob("*.mcap"))
    assert len(files) == 24 * 2  # 24 objects x 2 orientations in --quick
    for f in files:
        with open(f, "rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        topics = {c.topic for c in summary.channels.values()}
        assert {"/eye/image", "/eye/still", "/hand/still", "/myo/emg", "/myo/imu", "/events"} <= topics
        views = {s.view for s in read_stills(f)}
        assert views == {"eye", "hand"}
    session = json.loads((out / "recordings" / "demo" / "session.json").read_text())
    assert len(session["trials"]) == len(files)


def test_rankings_are_photos_times_labellers(demo_out):
    out, _ = demo_out
    table = pd.read_parquet(out / "rankings.parquet")
    first = table[~table["is_repeat"].astype(bool)]
    assert len(first) == 48 * 11
    assert first.groupby("image_id")["labeller_id"].nunique().eq(11).all()
    assert all(sorted(r) == [0, 1, 2, 3, 4] for r in first["ranking"])


def test_dataset_validates_and_splits_by_object(demo_out):
    out, _ = demo_out
    assert validate_dataset(out / "dataset") == []
    df = pd.read_parquet(out / "dataset" / "data", columns=["split", "object_id"])
    by_split = df.groupby("split")["object_id"].apply(set)
    assert set(by_split.index) == {"train", "validation", "test"}
    assert not (by_split["train"] & by_split["test"]) and not (by_split["train"] & by_split["validation"])


def test_checkpoint_loads_and_predicts(demo_out):
    out, _ = demo_out
    from dataset.predict import load_checkpoint, predict

    model, ckpt = load_checkpoint(out / "run", device="cpu")
    assert ckpt["taxonomy"]["grasps"][0]["id"] == "open_palm"
    pred = predict(out / "run", [out / "example_hand_still.jpg"])[0]
    assert sum(pred["probabilities"].values()) == pytest.approx(1.0, abs=1e-5)
    ids = [g["id"] for g in ckpt["taxonomy"]["grasps"]]
    assert sorted(pred["ranking"]) == sorted(ids)
    assert pred["ranking"][0] == max(pred["probabilities"], key=pred["probabilities"].get)


def test_report_and_held_out_numbers(demo_out):
    out, stderr = demo_out
    html = (out / "report.html").read_text()
    for word in ("record", "label", "dataset", "train", "evaluate", "chance AO"):
        assert word in html
    metrics = json.loads((out / "run" / "eval" / "test" / "metrics.json").read_text())
    assert metrics["ao"] > metrics["chance_ao"] + 0.05  # beats chance clearly on unseen objects
    assert metrics["chance_ao"] == pytest.approx(0.6)
    summary = json.loads((out / "demo_summary.json").read_text())
    assert [s["name"] for s in summary] == ["record", "label", "dataset", "train", "evaluate", "report"]
    assert "graspkit label serve --demo" in stderr


def test_bad_arguments_fail_clearly(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "graspkit", "demo", "--objects", "3", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--objects must be at least 12" in proc.stderr
