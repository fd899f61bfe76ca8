"""Training: loss falls, checkpoints round-trip, resume, early stopping, NaN guard."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dataset.folder import dataset_fingerprint
from dataset.trainer.models import BACKBONES, build_model
from dataset.trainer.predict import load_checkpoint
from dataset.trainer.run_files import read_checkpoint, read_metrics
from dataset.trainer.train import TrainConfig, TrainingDiverged, train


def cfg(data, out, **kw) -> TrainConfig:
    base = dict(data=str(data), out=str(out), backbone="tiny", epochs=2, lr=3e-3, batch_size=16,
                image_size=32, workers=0, progress=False, patience=0, plots=False)
    base.update(kw)
    return TrainConfig(**base)


def test_loss_falls_and_files_are_written(trained_run, tiny_data):
    run, res = trained_run
    h = res.history
    assert [r["epoch"] for r in h] == [1, 2, 3] and res.stopped == "completed"
    assert h[-1]["train_nll"] < h[0]["train_nll"]
    assert h[-1]["val_nll"] < h[0]["val_nll"]
    assert read_metrics(run) == h
    for key in ("train_nll", "val_nll", "val_ao", "val_top1", "val_kendall_tau", "lr", "images_per_s"):
        assert key in h[0]
    assert (run / "plots" / "training_curves.png").read_bytes()[:4] == b"\x89PNG"
    doc = json.loads((run / "run.json").read_text())
    assert doc["chance"]["ao"] == pytest.approx(0.6) and doc["chance"]["nll"] == pytest.approx(np.log(120))


def test_checkpoint_round_trips(trained_run, tiny_data):
    run, res = trained_run
    ckpt = read_checkpoint(run / "best.pt")
    assert ckpt["epoch"] == res.best_epoch
    assert ckpt["config"]["backbone"] == "tiny" and ckpt["config"]["lr"] == 1e-3
    assert ckpt["taxonomy"]["grasps"][2]["id"] == "power_sphere"
    assert ckpt["dataset"]["fingerprint"] == dataset_fingerprint(tiny_data)
    model, _ = load_checkpoint(run, "last")
    fresh = build_model("tiny", 5)
    fresh.load_state_dict(read_checkpoint(run / "last.pt")["model"])
    fresh.eval()
    x = torch.randn(3, 3, 48, 48)
    torch.testing.assert_close(model(x), fresh(x), rtol=0, atol=0)
    assert not torch.allclose(model(x), build_model("tiny", 5).eval()(x))


def test_resume_continues_exactly(tiny_data, tmp_path):
    straight = train(cfg(tiny_data, tmp_path / "a", epochs=2))
    train(cfg(tiny_data, tmp_path / "b", epochs=1))
    resumed = train(cfg(tiny_data, tmp_path / "b", epochs=2, resume=True))
    assert [r["epoch"] for r in resumed.history] == [1, 2]
    assert resumed.history[-1]["val_nll"] == pytest.approx(straight.history[-1]["val_nll"], abs=1e-6)
    a = read_checkpoint(tmp_path / "a" / "last.pt")["model"]
    b = read_checkpoint(tmp_path / "b" / "last.pt")["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k])
    assert len(read_metrics(tmp_path / "b")) == 2


def test_refuses_to_overwrite_or_resume_on_other_data(tiny_data, make_dataset, tmp_path):
    train(cfg(tiny_data, tmp_path / "r", epochs=1))
    before = (tmp_path / "r" / "last.pt").read_bytes()
    with pytest.raises(FileExistsError, match="already holds a run.*--resume"):
        train(cfg(tiny_data, tmp_path / "r", epochs=1))
    other = make_dataset("other", splits={"train": 3, "val": 2}, seed=9, size=32)
    with pytest.raises(ValueError, match="not the dataset this run was trained on"):
        train(cfg(other, tmp_path / "r", epochs=2, resume=True))
    with pytest.raises(ValueError, match="--backbone tiny"):
        train(cfg(tiny_data, tmp_path / "r", epochs=2, resume=True, backbone="resnet18"))
    assert (tmp_path / "r" / "last.pt").read_bytes() == before
    with pytest.raises(FileNotFoundError, match="start without --resume"):
        train(cfg(tiny_data, tmp_path / "new", resume=True))


def test_exploding_loss_stops_and_keeps_last_good_checkpoint(tiny_data, tmp_path):
    train(cfg(tiny_data, tmp_path / "r", epochs=1))
    good = (tmp_path / "r" / "last.pt").read_bytes()
    with pytest.raises(TrainingDiverged, match=r"(exploded|is nan|is inf).*epoch 2.*Kept: .*last.pt \(epoch 1\)"):
        train(cfg(tiny_data, tmp_path / "r", epochs=3, resume=True, lr=1e6, optimizer="adam"))
    assert (tmp_path / "r" / "last.pt").read_bytes() == good
    model, ckpt = load_checkpoint(tmp_path / "r", "last")
    assert ckpt["epoch"] == 1
    assert all(torch.isfinite(p).all() for p in model.parameters())
    assert len(read_metrics(tmp_path / "r")) == 1


def test_early_stopping_on_validation_nll(tiny_data, tmp_path):
    res = train(cfg(tiny_data, tmp_path / "r", epochs=6, lr=1e-7, patience=2, min_delta=0.5))
    assert res.stopped == "early_stopping"
    assert res.epochs_completed == 3 and res.best_epoch == 1
    assert read_checkpoint(tmp_path / "r" / "best.pt")["epoch"] == 1


def test_sigmoid_head_gives_log_worths_below_zero(tiny_data, tmp_path):
    res = train(cfg(tiny_data, tmp_path / "r", epochs=1, head="sigmoid"))
    model, _ = load_checkpoint(tmp_path / "r", "last")
    s = model(torch.randn(2, 3, 32, 32))
    assert s.shape == (2, 5) and bool((s < 0).all())
    assert np.isfinite(res.history[0]["val_nll"])


@pytest.mark.slow
@pytest.mark.parametrize("backbone", [b for b in BACKBONES if b != "tiny"])
def test_torchvision_backbones_output_n_log_worths(backbone):
    torch.manual_seed(0)
    model = build_model(backbone, 4).eval()
    size = 75 if backbone == "inception_v3" else 32
    with torch.no_grad():
        out = model(torch.randn(2, 3, size, size))
    assert out.shape == (2, 4)


def test_any_torchvision_classifier_gets_n_outputs_vit_included():
    from dataset.trainer.models import output_layer, torchvision_backbones

    assert {"vit_b_16", "convnext_tiny", "squeezenet1_0"} <= set(torchvision_backbones())
    torch.manual_seed(0)
    model = build_model("vit_b_32", 5, image_size=32).eval()
    assert output_layer(model.backbone, 5) == "heads.head"
    with torch.no_grad():
        out = model(torch.randn(2, 3, 32, 32))
    assert out.shape == (2, 5) and torch.isfinite(out).all()
    sq = build_model("squeezenet1_1", 3).eval()
    assert output_layer(sq.backbone, 3) == "classifier.1"
    with torch.no_grad():
        assert sq(torch.randn(1, 3, 64, 64)).shape == (1, 3)
    with pytest.raises(ValueError, match="multiple of 32"):
        train(cfg("unused", "unused", backbone="vit_b_32", image_size=48))


def test_weights_from_a_local_state_dict(tmp_path):
    import torchvision

    src = torchvision.models.resnet18(weights=None)
    torch.save(src.state_dict(), tmp_path / "r18.pth")
    model = build_model("resnet18", 5, weights=str(tmp_path / "r18.pth"))
    torch.testing.assert_close(model.backbone.conv1.weight, src.conv1.weight)
    assert model.backbone.fc.out_features == 5
    torch.save(torchvision.models.mobilenet_v3_small(weights=None).state_dict(), tmp_path / "mb.pth")
    with pytest.raises(ValueError, match="does not fit this backbone"):
        build_model("resnet18", 5, weights=str(tmp_path / "mb.pth"))
    with pytest.raises(FileNotFoundError, match="no such file"):
        build_model("resnet18", 5, weights=str(tmp_path / "missing.pth"))
    with pytest.raises(ValueError, match="unknown backbone"):
        build_model("vgg99", 5)


def test_config_errors_are_clear(tiny_data, tmp_path):
    with pytest.raises(ValueError, match="--lr must be > 0"):
        train(cfg(tiny_data, tmp_path / "r", lr=0))
    with pytest.raises(ValueError, match="inception_v3 needs images of at least 75"):
        train(cfg(tiny_data, tmp_path / "r", backbone="inception_v3", image_size=32))
    with pytest.raises(ValueError, match="--batch-size must be >= 1"):
        train(cfg(tiny_data, tmp_path / "r", batch_size=0))
    assert not (tmp_path / "r").exists()


def test_cli_trains_and_reports_divergence(tiny_data, tmp_path, capsys):
    from graspkit.cli import main

    args = ["train", "--data", str(tiny_data), "--out", str(tmp_path / "r"), "--backbone", "tiny",
            "--epochs", "1", "--batch-size", "16", "--image-size", "32", "--workers", "0", "--quiet"]
    assert main(args) == 0
    assert "completed after epoch 1" in capsys.readouterr().out
    assert main(args) == 2
    assert "already holds a run" in capsys.readouterr().err
    bad = args[:-1] + ["--resume", "--epochs", "2", "--lr", "1e6", "--quiet"]
    assert main(bad) == 2
    err = capsys.readouterr().err
    assert "graspkit train: error: loss" in err and "Lower --lr" in err and "Traceback" not in err


def test_cosine_schedule_warms_up_decays_and_resumes_exactly(tiny_data, tmp_path):
    from dataset.trainer.train import lr_factor

    assert lr_factor("constant", 7, 10) == 1.0
    assert lr_factor("cosine", 0, 10, warmup_steps=2) == pytest.approx(0.1)
    assert lr_factor("cosine", 2, 10, warmup_steps=2) == pytest.approx(1.0)
    assert lr_factor("cosine", 9, 10, warmup_steps=2, min_ratio=0.05) == pytest.approx(0.05)
    falling = [lr_factor("cosine", s, 10, 2) for s in range(2, 10)]
    assert falling == sorted(falling, reverse=True)
    kw = {"schedule": "cosine", "warmup_epochs": 1.0, "lr": 1e-3}
    straight = train(cfg(tiny_data, tmp_path / "a", epochs=3, **kw))
    lrs = [r["lr"] for r in straight.history]
    assert lrs[0] == pytest.approx(1e-4) and lrs[1] == pytest.approx(1e-3) and lrs[2] < lrs[1]
    ckpt = read_checkpoint(tmp_path / "a" / "last.pt")
    assert ckpt["scheduler"]["last_epoch"] > 0 and ckpt["config"]["schedule"] == "cosine"
    # a run of 1 epoch continued to 3: the schedule goes on from the saved step, stretched
    # over the new length (so epochs 2 and 3 start where the 3-epoch run's do)
    train(cfg(tiny_data, tmp_path / "b", epochs=1, **kw))
    assert read_checkpoint(tmp_path / "b" / "last.pt")["scheduler"]["last_epoch"] == ckpt["scheduler"]["last_epoch"] // 3
    train(cfg(tiny_data, tmp_path / "b", epochs=3, resume=True, **kw))
    resumed = read_metrics(tmp_path / "b")
    assert [r["lr"] for r in resumed[1:]] == pytest.approx(lrs[1:])
    with pytest.raises(ValueError, match="--schedule"):
        train(cfg(tiny_data, tmp_path / "c", schedule="step"))


class _Payload:
    """Not a tensor or plain value: unpickling it would run code of the file's choosing."""


def test_checkpoints_load_with_weights_only_and_refuse_anything_else(trained_run, tmp_path):
    from dataset.trainer.run_files import (
        CHECKPOINT_FORMAT,
        SIGNAL_CHECKPOINT_FORMAT,
        load_checkpoint_file,
    )

    run, _ = trained_run
    for name in ("best.pt", "last.pt"):
        assert torch.load(run / name, weights_only=True)["format"] == CHECKPOINT_FORMAT
    evil = tmp_path / "evil.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "model": {}, "x": _Payload()}, evil)
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        read_checkpoint(evil)
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        build_model("tiny", 5, weights=str(evil))
    with pytest.raises(ValueError, match="not a graspkit checkpoint"):
        load_checkpoint_file(run / "best.pt", expect=SIGNAL_CHECKPOINT_FORMAT)


def test_runs_saved_before_plain_versions_still_load(trained_run, tmp_path):
    """Older checkpoints stored torch.__version__ (torch's str subclass), not a str."""
    run, _ = trained_run
    ckpt = read_checkpoint(run / "best.pt")
    ckpt["torch_version"] = torch.__version__
    assert type(ckpt["torch_version"]) is not str
    torch.save(ckpt, tmp_path / "old.pt")
    model, loaded = load_checkpoint(tmp_path / "old.pt")
    assert loaded["epoch"] == ckpt["epoch"] and loaded["torch_version"] == str(torch.__version__)
