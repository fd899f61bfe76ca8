"""validate catches corrupted datasets; the CLI exits non-zero listing the problems."""

from __future__ import annotations

import json
import shutil

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from dataset.validate import validate_dataset
from graspkit.cli import main


@pytest.fixture
def copy(built, tmp_path):
    cfg, _ = built
    out = tmp_path / "ds"
    shutil.copytree(cfg.out, out)
    return out


def rewrite(path, fn):
    t = pq.read_table(path)
    pq.write_table(fn(t), path)


def set_column(t: pa.Table, name: str, values) -> pa.Table:
    i = t.schema.get_field_index(name)
    return t.set_column(i, t.schema.field(name), pa.array(values, type=t.schema.field(name).type))


def first(out, split="train"):
    return sorted((out / "data").glob(f"{split}-*.parquet"))[0]


def test_valid_dataset_has_no_problems(copy, capsys):
    assert validate_dataset(copy) == []
    assert main(["dataset", "validate", str(copy)]) == 0
    assert "valid" in capsys.readouterr().out


def test_bbox_outside_image(copy, capsys):
    def widen(t):
        xs = t.column("bbox_x_max").to_pylist()
        xs[0] = 500
        return set_column(t, "bbox_x_max", xs)

    rewrite(first(copy), widen)
    problems = validate_dataset(copy)
    assert len(problems) == 1 and "is not inside the 96x96 image" in problems[0]
    assert main(["dataset", "validate", str(copy)]) == 1
    assert "bbox" in capsys.readouterr().out


def test_object_in_two_splits(copy):
    test_obj = pq.read_table(first(copy, "test")).column("object_id")[0].as_py()

    def move(t):
        objs = t.column("object_id").to_pylist()
        objs[0] = test_obj
        return set_column(t, "object_id", objs)

    rewrite(first(copy), move)
    problems = validate_dataset(copy)
    assert any("appear in both" in p and test_obj in p for p in problems)


def test_invalid_rankings_and_labellers(copy):
    def spoil(t):
        rk = t.column("rankings").to_pylist()
        rk[0] = [[0, 1, 2, 3, 9]] + rk[0][1:]
        rk[1] = rk[1][:1]  # now fewer rankings than labeller ids
        return set_column(t, "rankings", rk)

    rewrite(first(copy), spoil)
    problems = validate_dataset(copy)
    assert any("out of range" in p for p in problems)
    assert any("labeller ids" in p for p in problems)


def test_taxonomy_in_info_is_used(copy):
    info_p = copy / "meta" / "info.json"
    info = json.loads(info_p.read_text())
    info["taxonomy"]["grasps"] = info["taxonomy"]["grasps"][:4]  # now 5-grasp rankings are wrong
    info_p.write_text(json.dumps(info))
    problems = validate_dataset(copy)
    assert any("taxonomy has 4 grasps" in p for p in problems)


def test_schema_counts_names_and_garbage(copy):
    rewrite(first(copy), lambda t: t.drop_columns(["aug_params"]))
    f = sorted((copy / "data").glob("train-*.parquet"))[-1]
    f.write_bytes(b"not parquet")
    problems = validate_dataset(copy)
    assert any("'aug_params' is missing" in p for p in problems)
    assert any("not a readable Parquet file" in p for p in problems)
    assert any("meta/info.json says train has" in p for p in problems)


def test_missing_shard_and_duplicates(copy):
    shards = sorted((copy / "data").glob("train-*.parquet"))
    dup = pq.read_table(shards[0])
    shards[1].unlink()
    rewrite(shards[2], lambda t: pa.concat_tables([t, dup]).combine_chunks())
    problems = validate_dataset(copy)
    assert any("not a complete 0..N-1 of N set" in p for p in problems)
    assert any("appears more than once" in p for p in problems)


def test_not_jpeg_and_split_column(copy):
    def spoil(t):
        imgs = t.column("image").to_pylist()
        imgs[0] = {"bytes": b"PNG...", "path": imgs[0]["path"]}
        t = set_column(t, "image", imgs)
        return set_column(t, "split", pc.replace_substring(t.column("split"), "train", "test").to_pylist())

    rewrite(first(copy), spoil)
    problems = validate_dataset(copy)
    assert any("not a JPEG" in p for p in problems)
    assert any("is in a train shard" in p for p in problems)


def test_not_a_dataset(tmp_path, capsys):
    assert validate_dataset(tmp_path)[0].endswith("(rerun the build to finish it)")
    assert main(["dataset", "validate", str(tmp_path / "none")]) == 1


def test_width_height_must_match_the_jpeg(copy):
    import cv2
    import numpy as np

    from dataset.validate import jpeg_size

    jpg = cv2.imencode(".jpg", np.zeros((30, 50, 3), np.uint8))[1].tobytes()
    assert jpeg_size(jpg) == (50, 30)
    rewrite(first(copy), lambda t: set_column(t, "width", [120] + t.column("width").to_pylist()[1:]))
    problems = validate_dataset(copy)
    assert any("width/height say 120x96 but the JPEG is 96x96" in p for p in problems)
