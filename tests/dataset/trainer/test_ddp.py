"""`graspkit train` under torchrun: two CPU processes (gloo) == one process on the same data."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from dataset.trainer.run_files import read_checkpoint, read_metrics
from dataset.trainer.train import TrainConfig, train

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.slow
def test_two_cpu_processes_equal_one(tiny_data, tmp_path):
    # one process, global batch 16
    single = train(TrainConfig(data=str(tiny_data), out=str(tmp_path / "one"), backbone="tiny",
                               epochs=2, lr=3e-3, batch_size=16, image_size=32, workers=0,
                               progress=False, patience=0, plots=False, seed=4))
    # two processes with 8 each, through the real command line
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT), MASTER_ADDR="127.0.0.1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "graspkit", "train", "--data", str(tiny_data), "--out", str(tmp_path / "two"),
           "--backbone", "tiny", "--epochs", "2", "--lr", "3e-3", "--batch-size", "8",
           "--image-size", "32", "--workers", "0", "--device", "cpu", "--patience", "0",
           "--seed", "4", "--quiet"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads((tmp_path / "two" / "run.json").read_text())["world_size"] == 2
    two = read_metrics(tmp_path / "two")
    assert [r["epoch"] for r in two] == [1, 2]
    for a, b in zip(single.history, two, strict=True):
        assert b["train_nll"] == pytest.approx(a["train_nll"], rel=1e-5)
        assert b["val_nll"] == pytest.approx(a["val_nll"], rel=1e-5)
    wa = read_checkpoint(tmp_path / "one" / "last.pt")["model"]
    wb = read_checkpoint(tmp_path / "two" / "last.pt")["model"]
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=1e-4, atol=1e-5)
    assert read_checkpoint(tmp_path / "two" / "last.pt")["config"]["batch_size"] == 8
