"""export (WebDataset read back by the webdataset library; re-cut Parquet) and inspect."""

from __future__ import annotations

import json
import math
import tarfile

import cv2
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from dataset.agreement import kendalls_w
from dataset.export import export_dataset, parse_size
from dataset.inspect import dataset_stats, format_stats, render_preview
from graspkit.cli import main


def test_parse_size():
    assert parse_size("256MB") == 256_000_000
    assert parse_size("1GiB") == 2**30
    assert parse_size("64 kb") == 64_000
    assert parse_size(4096) == 4096
    with pytest.raises(ValueError, match="256MB"):
        parse_size("lots")


def test_webdataset_export_reads_back(built, tmp_path):
    import webdataset as wds

    cfg, report = built
    out = tmp_path / "wds"
    files = export_dataset(cfg.out, out, format="webdataset", split="train", shard_size="100KB")
    assert len(files) > 1 and all(f.name.startswith("train-") and f.suffix == ".tar" for f in files)
    assert all(f.stat().st_size <= 100_000 + 20_000 for f in files)  # one sample may overflow a bit
    for f in files:  # keys never hold a dot: exactly one per member name
        with tarfile.open(f) as t:
            assert all(m.name.count(".") == 1 for m in t.getmembers())
    urls = [str(f) for f in files]
    ds = wds.WebDataset(urls, shardshuffle=False).decode("rgb8")
    seen = {}
    for s in ds:
        seen[s["__key__"]] = s
    df = pd.read_parquet(sorted((cfg.out / "data").glob("*.parquet")), filters=[("split", "==", "train")]).set_index("sample_id")
    assert set(seen) == set(df.index)
    key, sample = next(iter(seen.items()))
    meta = sample["json"]
    row = df.loc[key]
    assert meta["rankings"] == [list(r) for r in row["rankings"]]
    assert meta["labeller_ids"] == list(row["labeller_ids"])
    assert meta["bbox"] == [row.bbox_x_min, row.bbox_y_min, row.bbox_x_max, row.bbox_y_max]
    assert meta["taxonomy"][0] == "open_palm"
    assert sample["jpg"].shape == (96, 96, 3)
    assert json.loads((out / "_export.json").read_text())["files"] == [f.name for f in files]
    with pytest.raises(FileExistsError, match="--overwrite"):
        export_dataset(cfg.out, out, format="webdataset", split="train")


def test_parquet_export_recuts_shards(built, tmp_path):
    cfg, report = built
    out = tmp_path / "pq"
    assert main(["dataset", "export", str(cfg.out), "--format", "parquet", "--split", "train",
                 "--shard-size", "80KB", "--out", str(out)]) == 0
    files = sorted(out.glob("train-*.parquet"))
    assert len(files) >= 2 and files[0].name == f"train-00000-of-{len(files):05d}.parquet"
    got = pd.read_parquet(out).sort_values("sample_id").reset_index(drop=True)
    want = pd.read_parquet(sorted((cfg.out / "data").glob("*.parquet")), filters=[("split", "==", "train")])
    want = want.sort_values("sample_id").reset_index(drop=True)
    pd.testing.assert_frame_equal(got, want)
    assert pq.read_schema(files[0]).names == list(want.columns)
    assert main(["dataset", "export", str(cfg.out), "--split", "nope", "--out", str(tmp_path / "x")]) == 2


def test_inspect_stats_match_the_rows(built):
    cfg, report = built
    st = dataset_stats(cfg.out)
    df = pd.read_parquet(sorted((cfg.out / "data").glob("*.parquet")), columns=["split", "object_id", "source_image_id", "rankings"])
    for s, c in report.counts.items():
        assert st.rows[s] == c["rows"] and st.photos[s] == c["sources"]
        part = df[df.split == s].drop_duplicates("source_image_id")
        firsts = np.bincount([r[0] for rk in part.rankings for r in rk], minlength=5)
        assert st.first_choice[s] == firsts.tolist()
        ws = [kendalls_w(np.stack(rk)) for rk in part.rankings]
        assert math.isclose(st.kendall_w[s], float(np.mean(ws)))
        assert sum(st.objects[s].values()) == c["rows"]
        assert st.labellers[s] == 3
    text = format_stats(st)
    assert "medium_wrap" in text and "train" in text and "W" in text


def test_inspect_cli_and_preview(built, tmp_path, capsys):
    cfg, _ = built
    png = tmp_path / "sheet.png"
    assert main(["dataset", "inspect", str(cfg.out), "--preview", str(png), "-n", "8"]) == 0
    out = capsys.readouterr().out
    assert "first choice" in out and f"preview written to {png}" in out
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] >= 96 * 3
    # the boxes are drawn in green on the preview
    green = (img[..., 1] > 200) & (img[..., 0] < 80) & (img[..., 2] < 80)
    assert green.sum() > 50
    p = render_preview(cfg.out, tmp_path / "t.png", split="test", n=2)
    assert cv2.imread(str(p)).shape[1] == 2 * 224
