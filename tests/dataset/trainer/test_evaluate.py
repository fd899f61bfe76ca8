"""Evaluation maths on fixed scores (hand-computed) and on a trained run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dataset import plackett_luce as pl
from dataset.agreement import consensus_ranking
from dataset.ranking import positions
from dataset.taxonomy import Taxonomy
from dataset.trainer.evaluate import evaluate_run
from dataset.trainer.metrics import calibration, evaluate_scores, format_report
from graspkit.cli import main

TAX3 = Taxonomy.from_ids(["a", "b", "c"])


def fixed_case():
    scores = np.array([[2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # predicted rankings [0,1,2] and [2,0,1]
    rankings = np.array([[[0, 1, 2], [0, 2, 1]], [[1, 0, 2], [-1, -1, -1]]])
    mask = np.array([[True, True], [True, False]])
    return scores, rankings, mask


def test_metrics_match_hand_computed_values():
    m = evaluate_scores(*fixed_case(), TAX3)
    assert m["n_images"] == 2 and m["n_rankings"] == 3
    # AO: [0,1,2] vs [0,1,2] = 1; vs [0,2,1] = (1 + 1/2 + 1)/3; [2,0,1] vs [1,0,2] = (0 + 1/2 + 1)/3
    assert m["ao"] == pytest.approx((1 + 2.5 / 3 + 1.5 / 3) / 3)
    assert m["chance_ao"] == pytest.approx(2 / 3)  # (1/3 + 2/3 + 1) / 3 for n = 3
    # top-1: image 0 plurality a (pred a), image 1 plurality b (pred c)
    assert m["top1"] == pytest.approx(0.5) and m["chance_top1"] == pytest.approx(1 / 3)
    # Kendall tau: 1, 1/3 (one discordant pair of three), -1 (all three discordant)
    assert m["kendall_tau"] == pytest.approx((1 + 1 / 3 - 1) / 3)
    e = math.exp
    nll = [
        -(2 - math.log(e(2) + e(1) + 1)) - (1 - math.log(e(1) + 1)),  # a,b,c under (2,1,0)
        -(2 - math.log(e(2) + e(1) + 1)) - (0 - math.log(e(1) + 1)),  # a,c,b
        -(0 - math.log(2 + e(1))) - (0 - math.log(1 + e(1))),  # b,a,c under (0,0,1)
    ]
    assert m["nll"] == pytest.approx(np.mean(nll))
    assert m["chance_nll"] == pytest.approx(math.log(6))
    # calibration: P(first) = softmax; first-choice frequencies (1,0,0) and (0,1,0)
    p = pl.top1_probabilities(fixed_case()[0])
    per = m["calibration"]["per_grasp"]
    assert per["a"]["mean_predicted"] == pytest.approx(p[:, 0].mean())
    assert per["a"]["first_choice_frequency"] == pytest.approx(0.5)
    assert per["c"]["first_choice_frequency"] == 0.0
    # the labellers' ceiling needs >= 2 rankings: image 0, each vs the other (AO (1+.5+1)/3)
    assert m["ceiling_ao"] == pytest.approx(2.5 / 3)
    assert "Average overlap".lower() in format_report(m).lower()


def test_calibration_bins_by_hand():
    c = calibration(np.array([[0.9, 0.1]]), np.array([[1.0, 0.0]]), bins=2)
    assert c["ece"] == pytest.approx(0.1)
    assert [b["count"] for b in c["bins"]] == [1, 1]
    assert c["bins"][1]["mean_predicted"] == pytest.approx(0.9) and c["bins"][1]["mean_observed"] == 1.0


def _noisy_rankings(n_img=30, labellers=5, seed=0):
    rng = np.random.default_rng(seed)
    truth = rng.normal(scale=1.5, size=(n_img, 5))
    return pl.sample(truth, rng=rng, size=labellers).transpose(1, 0, 2)  # (N, L, n)


def test_consensus_model_scores_the_ceiling():
    r = _noisy_rankings()
    cons = np.stack([consensus_ranking(ri, 5) for ri in r])
    scores = -positions(cons).astype(float)  # scores that rank grasps as the consensus does
    m = evaluate_scores(scores, r)
    assert m["ao"] == pytest.approx(m["consensus_ao"])
    assert m["ao"] >= m["ceiling_ao"] > m["chance_ao"]
    rand = evaluate_scores(np.random.default_rng(1).normal(size=scores.shape), r)
    assert rand["ao"] < m["ceiling_ao"]
    # unanimous labellers: consensus, ceiling and the model all reach 1
    same = np.repeat(r[:, :1], 4, axis=1)
    cons = -positions(same[:, 0]).astype(float)
    u = evaluate_scores(cons, same)
    assert u["ao"] == u["ceiling_ao"] == u["consensus_ao"] == 1.0 and u["top1"] == 1.0
    assert u["kendall_tau"] == 1.0


def test_kl_is_zero_for_the_labellers_own_fit():
    r = _noisy_rankings(n_img=6)
    fits = np.stack([pl.fit(ri, 5) for ri in r])
    m = evaluate_scores(fits, r)
    assert m["kl"] == pytest.approx(0.0, abs=1e-9)
    assert m["kl_uniform"] > 0.05
    shifted = evaluate_scores(fits + 3.0, r)  # log-worths are defined up to a constant
    assert shifted["kl"] == pytest.approx(0.0, abs=1e-9)


def test_bad_scores_are_refused():
    s, r, mask = fixed_case()
    with pytest.raises(ValueError, match="NaN"):
        evaluate_scores(np.full_like(s, np.nan), r, mask)
    with pytest.raises(ValueError, match="rankings must be"):
        evaluate_scores(s[:, :2], r, mask)
    with pytest.raises(ValueError, match="nothing to evaluate"):
        evaluate_scores(s, r, np.zeros_like(mask))


def test_evaluate_run_and_cli(trained_run, tiny_data, capsys):
    run, _ = trained_run
    m = evaluate_run(run, "test", progress=False)
    assert m["n_images"] == 20 and m["n_rankings"] == 60 and m["same_dataset"]
    assert m["chance_ao"] == pytest.approx(0.6)
    assert 0 <= m["ao"] <= 1 and 0.5 < m["ceiling_ao"] <= 1
    z = np.load(run / "eval" / "test" / "scores.npz")
    assert z["scores"].shape == (20, 5)
    # the stored scores re-evaluate to the same numbers (I/O and maths agree)
    again = evaluate_scores(z["scores"], z["rankings"], z["mask"])
    assert again["ao"] == pytest.approx(m["ao"]) and again["nll"] == pytest.approx(m["nll"])

    assert main(["evaluate", str(run), "--split", "test", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ao"] == pytest.approx(m["ao"])
    for name in ("training_curves.png", "reliability_test.png", "samples_test.png"):
        assert (run / "plots" / name).read_bytes()[:4] == b"\x89PNG"
    assert main(["evaluate", str(run), "--split", "val", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "average overlap %" in text and "60.00" in text


def test_evaluate_refuses_another_taxonomy(trained_run, make_dataset, capsys):
    run, _ = trained_run
    swapped = Taxonomy.from_ids(["medium_wrap", "open_palm", "power_sphere", "parallel_extension",
                                 "palmar_pinch"])
    other = make_dataset("swapped", splits={"test": 2}, taxonomy=swapped, size=48)
    with pytest.raises(ValueError, match="taxonomy mismatch"):
        evaluate_run(run, "test", data=other, write=False, progress=False)
    assert main(["evaluate", str(run), "--data", str(other)]) == 2
    assert "taxonomy mismatch" in capsys.readouterr().err
    assert main(["evaluate", str(run / "nope")]) == 2
    assert "not found" in capsys.readouterr().err
