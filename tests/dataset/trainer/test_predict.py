"""Prediction from a run folder: probabilities, ranked list, CLI, bad images."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from dataset import plackett_luce as pl
from dataset.shard_reader import preprocess
from dataset.trainer.predict import load_checkpoint, predict
from graspkit.cli import main


def test_predict_matches_the_model_by_hand(trained_run, grasp_image_files):
    run, _ = trained_run
    res = predict(run, grasp_image_files)
    assert [r["image"] for r in res] == [str(p) for p in grasp_image_files]
    model, ckpt = load_checkpoint(run)
    rgb = [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB) for p in grasp_image_files]
    x = torch.from_numpy(np.stack([preprocess(a, 48) for a in rgb]))
    with torch.no_grad():
        s = model(x).numpy().astype(np.float64)
    probs = pl.top1_probabilities(s)
    ids = [g["id"] for g in ckpt["taxonomy"]["grasps"]]
    for r, sc, p in zip(res, s, probs, strict=True):
        assert r["scores"] == pytest.approx(sc.tolist(), abs=1e-6)
        assert [r["probabilities"][g] for g in ids] == pytest.approx(p.tolist(), abs=1e-6)
        assert sum(r["probabilities"].values()) == pytest.approx(1.0)
        assert r["ranking"] == [ids[i] for i in np.argsort(-sc, kind="stable")]
    # arrays and encoded bytes give the same answer as files
    same = predict(run, [rgb[0], grasp_image_files[1].read_bytes()])
    assert same[0]["scores"] == pytest.approx(res[0]["scores"], abs=1e-6)
    assert same[1]["scores"] == pytest.approx(res[1]["scores"], abs=1e-6)


def test_predict_cli_table_and_json(trained_run, grasp_image_files, capsys):
    run, _ = trained_run
    assert main(["predict", str(run), str(grasp_image_files[0]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 1 and len(out[0]["ranking"]) == 5
    assert main(["predict", str(run), *map(str, grasp_image_files)]) == 0
    text = capsys.readouterr().out
    assert text.count("1. ") == 3 and "%" in text


def test_predict_bad_inputs(trained_run, tmp_path, capsys):
    run, _ = trained_run
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not an image")
    with pytest.raises(ValueError, match="not a decodable"):
        predict(run, [bad])
    assert main(["predict", str(run), str(tmp_path / "missing.jpg")]) == 2
    assert "not found" in capsys.readouterr().err
    with pytest.raises(ValueError, match="RGB uint8"):
        predict(run, [np.zeros((4, 4), dtype=np.float32)])
    with pytest.raises(FileNotFoundError, match="has the run finished an epoch"):
        predict(tmp_path, [bad])
