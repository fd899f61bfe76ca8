"""The streaming PyTorch dataset over real Parquet shards."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from dataset.folder import dataset_fingerprint
from dataset.shard_reader import scan_split
from dataset.taxonomy import Taxonomy
from dataset.trainer.torch_data import ShardRankingDataset, make_loader


def _all(ds, workers=0):
    return list(make_loader(ds, workers=workers))


def test_batches_shapes_and_every_sample_once(tiny_data):
    ds = ShardRankingDataset(tiny_data, "train", batch_size=16, image_size=32, shuffle=True, seed=3)
    batches = _all(ds)
    assert len(batches) == len(ds) == 3  # 40 rows: 16 + 16 + 8
    b = batches[0]
    assert b["image"].shape == (16, 3, 32, 32) and b["image"].dtype.is_floating_point
    assert b["rankings"].shape == (16, 3, 5) and b["mask"].shape == (16, 3)
    assert bool(b["mask"].all())
    ids = [s for b in batches for s in b["sample_id"]]
    assert len(ids) == len(set(ids)) == 40
    # the rankings delivered are the ones stored in the shards, row for row
    stored = {}
    for shard in sorted((tiny_data / "data").glob("train-*.parquet")):
        t = pq.read_table(shard, columns=["sample_id", "rankings", "object_id"]).to_pylist()
        stored.update({r["sample_id"]: r for r in t})
    for b in batches:
        for sid, obj, r in zip(b["sample_id"], b["object_id"], b["rankings"].tolist(), strict=True):
            assert stored[sid]["rankings"] == r and stored[sid]["object_id"] == obj


def test_shuffle_is_seeded_per_epoch(tiny_data):
    ds = ShardRankingDataset(tiny_data, "train", batch_size=8, image_size=16, shuffle=True, seed=1)
    first = [s for b in _all(ds) for s in b["sample_id"]]
    again = [s for b in _all(ds) for s in b["sample_id"]]
    ds.set_epoch(1)
    other = [s for b in _all(ds) for s in b["sample_id"]]
    assert first == again
    assert first != other and sorted(first) == sorted(other)


def test_workers_and_ranks_partition_the_same_global_batches(tiny_data):
    """1 process with batch 16 == 2 ranks x batch 8 == 2 workers: same samples, same pixels."""
    one = _all(ShardRankingDataset(tiny_data, "train", batch_size=16, image_size=16, shuffle=True,
                                   train_transforms=True, seed=5))
    ranks = [_all(ShardRankingDataset(tiny_data, "train", batch_size=8, image_size=16, shuffle=True,
                                      train_transforms=True, seed=5, rank=r, world_size=2), workers=2)
             for r in range(2)]
    assert len(ranks[0]) == len(ranks[1]) == len(one)
    for g, a, b in zip(one, ranks[0], ranks[1], strict=True):
        assert g["sample_id"] == a["sample_id"] + b["sample_id"]
        np.testing.assert_array_equal(g["image"].numpy(), np.concatenate([a["image"], b["image"]]))
        assert a["global_rankings"] == b["global_rankings"] == int(g["mask"].sum())


def test_memory_is_bounded_by_row_groups(make_dataset):
    data = make_dataset(splits={"train": 25}, row_group_size=10, shards=1, size=16)  # 100 rows
    ds = ShardRankingDataset(data, "train", batch_size=4, image_size=16, shuffle=True, shuffle_window=2)
    n = sum(len(b["sample_id"]) for b in _all(ds))
    assert n == 100
    # at most one shuffle window of row groups, plus one the batch straddles into
    assert 0 < ds.max_rows_buffered <= (2 + 1) * 10


def test_shuffle_mixes_row_groups(make_dataset):
    """Copies of one photo sit together in a row group: batches must mix row groups."""
    data = make_dataset(splits={"train": 25}, row_group_size=10, shards=1, size=16)  # 100 rows
    ds = ShardRankingDataset(data, "train", batch_size=10, image_size=16, shuffle=True, shuffle_window=4)
    unit_of = lambda i: int(np.searchsorted(ds.index.unit_start, i, side="right") - 1)  # noqa: E731
    first = ds.global_batches()[0]
    assert len({unit_of(i) for i in first}) >= 3
    one = ShardRankingDataset(data, "train", batch_size=10, image_size=16, shuffle=True, shuffle_window=1)
    assert len({unit_of(i) for i in one.global_batches()[0]}) == 1
    assert sorted(ds.stream().tolist()) == list(range(100))
    with pytest.raises(ValueError, match="shuffle_window"):
        ShardRankingDataset(data, "train", batch_size=4, shuffle_window=0)


def test_variable_labellers_and_top_k_are_padded_and_masked(make_dataset):
    data = make_dataset(splits={"train": 3}, vary=True, labellers=3, size=16)
    ds = ShardRankingDataset(data, "train", batch_size=12, image_size=16)
    (b,) = _all(ds)
    idx = scan_split(data, "train")
    assert b["rankings"].shape[1] == idx.r_max == 3
    counts = b["mask"].sum(1).tolist()
    assert set(counts) == {1, 2, 3}
    r = b["rankings"].numpy()
    assert np.all(r[~b["mask"].numpy()] == -1)
    topk = r[b["mask"].numpy()]
    assert {int((row != -1).sum()) for row in topk} == {3, 5}


def test_bad_inputs_give_clear_errors(make_dataset, tiny_data, tmp_path):
    missing = make_dataset("missing", drop_columns=("rankings",), size=16)
    with pytest.raises(ValueError, match=r"lacks column\(s\) \['rankings'\]"):
        ShardRankingDataset(missing, "train", batch_size=4)

    with pytest.raises(ValueError, match="split 'nope' has no shards.*splits present: \\['test', 'train', 'val'\\]"):
        ShardRankingDataset(tiny_data, "nope", batch_size=4)

    empty = make_dataset("empty", splits={"train": 2, "val": 0}, size=16)
    with pytest.raises(ValueError, match="split 'val' .* is empty"):
        ShardRankingDataset(empty, "val", batch_size=4)

    four = make_dataset("four", splits={"train": 2}, size=16,
                        taxonomy=Taxonomy.from_ids(["a", "b", "c", "d"]))
    with pytest.raises(ValueError, match="taxonomy has 4"):
        ShardRankingDataset(four, "train", batch_size=4)

    with pytest.raises(ValueError, match="taxonomy mismatch"):
        ShardRankingDataset(tiny_data, "train", batch_size=4,
                            taxonomy=Taxonomy.from_ids(["medium_wrap", "open_palm", "power_sphere",
                                                        "parallel_extension", "palmar_pinch"]))

    corrupt = make_dataset("corrupt", splits={"test": 2}, corrupt_rows=(2,), size=16)
    ds = ShardRankingDataset(corrupt, "test", batch_size=4, image_size=16)
    with pytest.raises(ValueError, match=r"sample 'S1--.*c0'.*not a decodable JPEG"):
        _all(ds)

    with pytest.raises(FileNotFoundError, match="meta/info.json"):
        ShardRankingDataset(tmp_path, "train", batch_size=4)


def test_fingerprint_changes_with_the_data(make_dataset):
    a = make_dataset("a", splits={"train": 2}, size=16)
    fp = dataset_fingerprint(a)
    assert fp == dataset_fingerprint(a)
    info = json.loads((a / "meta" / "info.json").read_text())
    info["note"] = "edited"
    (a / "meta" / "info.json").write_text(json.dumps(info))
    assert dataset_fingerprint(a) != fp
