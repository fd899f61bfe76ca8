"""The demo's signals stage: EMG and image+EMG models on the dataset's trials config, the
modalities side by side (AO against chance, the image-blind baseline and the labellers'
ceiling). Kept out of ``graspkit/demo.py`` so the demo's own stages stay as they are."""

from __future__ import annotations

import time


def stage_signals(ctx):
    from dataset.trainer.signals import (
        SignalTrainConfig,
        evaluate_trials_run,
        train_signals,
        trial_files,
    )

    from .demo import StageResult

    t0 = time.perf_counter()
    cfg = ctx.config
    data = ctx.state.get("dataset")
    if data is None or not trial_files(data, "train") or not trial_files(data, "test"):
        return StageResult("signals", 0.0, {"skipped": "the dataset has no trials of train and test"})
    image_run = cfg.out / "run"
    epochs = 15 if cfg.quick else 30
    runs = {"emg": cfg.out / "run_emg", "image+emg": cfg.out / "run_fusion"}
    train_signals(SignalTrainConfig(str(data), str(runs["emg"]), "emg", epochs=epochs, seed=cfg.seed,
                                    progress=False))
    train_signals(SignalTrainConfig(str(data), str(runs["image+emg"]), "image+emg", epochs=epochs,
                                    seed=cfg.seed, image_run=str(image_run) if (image_run / "best.pt").is_file()
                                    else None, image_epochs=3, progress=False))
    m = evaluate_trials_run(runs["image+emg"], "test")
    ctx.state["modalities"] = m
    summary = {"trials (test)": m["n_trials"], "chance AO": round(m["chance_ao"], 3)}
    for name, v in m["modalities"].items():
        summary[f"AO {name}"] = round(v["ao"], 3)
    summary["labellers' ceiling AO"] = round(m["ceiling_ao"], 3)
    summary["note"] = ("EMG window 0-1.5 s after the cue; simulated EMG depends on the grasp the "
                       "simulated subject used (acquisition/sim/biosignals.py)")
    files = [str(runs["image+emg"] / "eval" / "test" / "metrics.json")]
    return StageResult("signals", time.perf_counter() - t0, summary, files)
