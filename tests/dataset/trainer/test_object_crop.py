"""The object's square: geometry, the loader's crop, a run trained on it, predict and export."""

from __future__ import annotations

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
import torch

from augment.segment import object_box
from dataset.object_crop import CropSpec, apply_crop, border_level, crop_to_box, square_around
from dataset.schema import BOX_COLUMNS
from dataset.shard_reader import decode_image, preprocess
from dataset.trainer.predict import format_predictions, load_checkpoint, predict
from dataset.trainer.predictor import open_model
from dataset.trainer.torch_data import ShardRankingDataset

from .conftest import write_dataset


# -- geometry ------------------------------------------------------------------------------
def test_square_is_centred_on_the_box_and_holds_its_longer_side():
    assert square_around((10, 20, 30, 30), margin=1.0) == (10, 15, 20)
    x0, y0, side = square_around((10, 20, 30, 30), margin=1.5)
    assert side == 30 and (x0 + side / 2, y0 + side / 2) == (20, 25)
    assert square_around((5, 5, 7, 6), margin=1.0, min_side=8)[2] == 8  # a speck: never below min_side


def test_crop_keeps_the_box_pixels_and_fills_outside_with_the_border_level():
    rng = np.random.default_rng(0)
    img = np.full((40, 60, 3), 30, dtype=np.uint8)
    img[10:20, 40:58] = rng.integers(100, 255, (10, 18, 3), dtype=np.uint8)
    out = crop_to_box(img, (40, 10, 58, 20), margin=1.0)
    assert out.shape == (18, 18, 3)
    assert np.array_equal(out[4:14], img[10:20, 40:58])  # the box, untouched, centred
    assert (out[:4] == 30).all() and (out[14:] == 30).all()
    # a square that leaves the picture: what lies outside is the background's level, no edge
    out = crop_to_box(img, (40, 10, 58, 20), margin=2.0)
    assert out.shape == (36, 36, 3)
    assert (out[:, -4:] == border_level(img)).all()
    assert np.array_equal(border_level(img), [30, 30, 30])


def test_bad_boxes_and_specs_say_what_is_wrong():
    img = np.zeros((8, 8, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="empty box"):
        crop_to_box(img, (5, 5, 5, 7))
    with pytest.raises(ValueError, match="unknown crop 'tight'"):
        CropSpec("tight")
    with pytest.raises(ValueError, match="margin must be >= 1"):
        CropSpec("box", margin=0.8)
    assert apply_crop(img, CropSpec(), (0, 0, 2, 2)) is img  # no crop asked: the picture as it is
    assert CropSpec.from_config({"image_size": 64}) == CropSpec()  # a run from before crops
    assert CropSpec.from_config({"crop": "box", "crop_margin": 1.5}).margin == 1.5
    assert CropSpec.from_config({"crop": {"kind": "box", "margin": 1.2, "min_side": 8}}) == CropSpec("box", 1.2)


# -- the loader ----------------------------------------------------------------------------
def _with_boxes(root, box):
    """Rewrite every shard's box columns to ``box`` (the generator stores the whole picture)."""
    for f in sorted((root / "data").glob("*.parquet")):
        t = pq.read_table(f)
        for name, v in zip(BOX_COLUMNS, box, strict=True):
            t = t.set_column(t.schema.get_field_index(name), name,
                             pc.cast(pa.array(np.full(t.num_rows, v)), pa.int32()))
        pq.write_table(t, f, row_group_size=8)
    return root


def test_the_loader_cuts_each_sample_to_its_box(tmp_path):
    root = _with_boxes(write_dataset(tmp_path / "ds", {"train": 5, "val": 5}, size=48), (12, 8, 36, 28))
    spec = CropSpec("box", margin=1.25)
    ds = ShardRankingDataset(root, "val", batch_size=4, image_size=32, crop=spec)
    whole = ShardRankingDataset(root, "val", batch_size=4, image_size=32)
    b, w = next(iter(ds)), next(iter(whole))
    blobs = pq.read_table(sorted((root / "data").glob("val-*.parquet"))[0]).column("image").combine_chunks()
    first = decode_image(blobs.field("bytes")[0].as_py())
    want = preprocess(crop_to_box(first, (12, 8, 36, 28), 1.25), 32)
    assert b["image"].shape == w["image"].shape == (4, 3, 32, 32)
    np.testing.assert_allclose(b["image"][0].numpy(), want, atol=1e-6)
    assert not np.allclose(b["image"][0].numpy(), w["image"][0].numpy())
    assert b["sample_id"] == w["sample_id"]  # the same samples, in the same order


# -- a run trained on crops: its checkpoint, predict and export carry the crop ---------------
@pytest.fixture(scope="module")
def crop_run(tmp_path_factory):
    from dataset.trainer.train import TrainConfig, train

    root = tmp_path_factory.mktemp("crop")
    data = _with_boxes(write_dataset(root / "ds", {"train": 5, "val": 5, "test": 5}, size=48), (6, 6, 42, 42))
    out = root / "run"
    train(TrainConfig(data=str(data), out=str(out), backbone="tiny", epochs=1, batch_size=16, image_size=32,
                      workers=0, progress=False, plots=False, patience=0, crop="box", crop_margin=1.1))
    return out, data


def _curtain_photo(tmp_path):
    """A hand-view photo as the study takes them: one bright object on a black curtain."""
    img = np.full((240, 320, 3), 12, dtype=np.uint8)
    cv2.rectangle(img, (100, 60), (219, 139), (40, 200, 40), -1)  # x 100..219, y 60..139 inclusive
    p = tmp_path / "curtain.png"
    cv2.imwrite(str(p), img)
    return p, img[..., ::-1].copy()


def test_a_box_run_stores_its_crop_and_predict_cuts_photos_the_same_way(crop_run, tmp_path):
    run, _ = crop_run
    _model, ckpt = load_checkpoint(run)
    assert ckpt["config"]["crop"] == "box" and ckpt["config"]["crop_margin"] == 1.1
    assert open_model(run).crop == CropSpec("box", 1.1)
    photo, rgb = _curtain_photo(tmp_path)
    box, why = object_box(rgb)
    assert why == "" and box == pytest.approx((100, 60, 220, 140), abs=2)
    res = predict(run, [photo], find_box=object_box)[0]
    assert res["input"]["crop"] == "box" and res["input"]["found"] is True
    # the same as cutting by hand and running the model
    model, _ = load_checkpoint(run)
    x = preprocess(crop_to_box(rgb, res["input"]["box"], 1.1), 32)[None]
    with torch.no_grad():
        want = model(torch.from_numpy(x)).numpy()[0]
    assert res["scores"] == pytest.approx(want.tolist(), abs=1e-5)
    # a box given by the caller is used as it is
    given = predict(run, [rgb], boxes=[(0, 0, 160, 120)])[0]
    assert given["input"] == {"crop": "box", "box": [0, 0, 160, 120], "found": False}
    assert "cut to the object's box" in format_predictions([res])
    with pytest.raises(ValueError, match="1 boxes for 2 images"):
        predict(run, [rgb, rgb], boxes=[None])


def test_no_object_found_uses_the_whole_picture_and_says_why(crop_run):
    run, _ = crop_run
    grey = np.full((120, 160, 3), 128, dtype=np.uint8)  # no curtain, no object
    res = predict(run, [grey], find_box=object_box)[0]
    assert res["input"]["crop"] == "whole picture" and res["input"]["box"] is None and res["input"]["why"]
    assert predict(run, [grey])[0]["input"]["why"] == "no box was given and no box finder"
    assert "whole picture: the model expects the object's box" in format_predictions([res])
    assert sum(res["probabilities"].values()) == pytest.approx(1.0)


def test_an_exported_box_model_carries_its_crop(crop_run, tmp_path):
    from dataset.trainer.export import export_run

    run, data = crop_run
    res = export_run(run, fmt="torchscript", out=tmp_path / "m.pt", data=data, check_split="test")
    ex = open_model(res.path)
    assert ex.crop == CropSpec("box", 1.1)
    assert res.metadata["input"]["crop"] == {"kind": "box", "margin": 1.1, "min_side": 8}
    assert any("cut to the square" in s for s in res.metadata["input"]["preprocessing"]["steps"])
    assert res.metadata["checks"]["max_abs_diff"] < 1e-4  # checked on the cropped test images
    photo, _ = _curtain_photo(tmp_path)
    a, b = predict(run, [photo], find_box=object_box)[0], predict(res.path, [photo], find_box=object_box)[0]
    assert a["input"] == b["input"] and b["scores"] == pytest.approx(a["scores"], abs=1e-4)


def test_sample_figures_outline_the_square_the_model_sees(crop_run):
    from dataset.trainer.plots import _images_by_id

    _, data = crop_run
    sid = pq.read_table(sorted((data / "data").glob("test-*.parquet"))[0], columns=["sample_id"]).column(0)[0].as_py()
    plain = _images_by_id(data, "test", [sid])[sid]
    drawn = _images_by_id(data, "test", [sid], CropSpec("box", 1.1))[sid]
    x0, y0, side = square_around((6, 6, 42, 42), 1.1)
    assert tuple(drawn[y0 + side // 2, max(x0, 0)]) == (255, 220, 0)  # the square's left edge
    assert not np.array_equal(plain, drawn) and plain.shape == drawn.shape
