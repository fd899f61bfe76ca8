"""Admin numbers as pure functions over export rows."""

from __future__ import annotations

import math

import numpy as np

from dataset.agreement import kendalls_w, leave_one_out_tau
from dataset.ranking import kendall_tau
from labelling_app import analytics


def row(lab, image, ranking, initial=(4, 3, 2, 1, 0), t=5.0, repeat=False, unsure=False):
    return {"labeller_id": lab, "image_id": image, "ranking": list(ranking), "initial_order": list(initial),
            "time_spent_s": t, "is_repeat": repeat, "unsure": unsure}


ROWS = [
    row("a", "img1", [0, 1, 2, 3, 4]), row("b", "img1", [0, 1, 2, 4, 3]), row("c", "img1", [1, 0, 2, 3, 4]),
    row("a", "img2", [4, 3, 2, 1, 0], t=0.5),  # unchanged and fast
    row("b", "img2", [3, 4, 2, 1, 0]),
    row("a", "img1", [0, 2, 1, 3, 4], repeat=True),  # a's second look at img1
]


def test_image_agreement_uses_first_showings_only():
    out = {i["image_id"]: i for i in analytics.image_agreement(ROWS, 5)}
    assert out["img1"]["m"] == 3
    assert math.isclose(out["img1"]["w"], kendalls_w([[0, 1, 2, 3, 4], [0, 1, 2, 4, 3], [1, 0, 2, 3, 4]]))
    assert out["img1"]["consensus"] == [0, 1, 2, 3, 4]
    assert out["img2"]["m"] == 2


def test_labeller_agreement_is_leave_one_out_tau_over_images_with_three_labellers():
    out = analytics.labeller_agreement(ROWS)
    loo = leave_one_out_tau(np.array([[0, 1, 2, 3, 4], [0, 1, 2, 4, 3], [1, 0, 2, 3, 4]]))
    assert set(out) == {"a", "b", "c"}  # img2 has only two labellers: not counted
    assert math.isclose(out["a"]["tau"], loo[0]) and out["a"]["images"] == 1
    assert math.isclose(out["c"]["tau"], loo[2])


def test_test_retest_pairs_first_and_repeat():
    out = analytics.test_retest(ROWS)
    assert list(out) == ["a"]
    assert math.isclose(out["a"]["tau"], kendall_tau([0, 1, 2, 3, 4], [0, 2, 1, 3, 4]))
    assert out["a"]["pairs"] == 1 and out["a"]["identical"] == 0


def test_suspicious_and_position_bias():
    sus = analytics.suspicious(ROWS, fast_s=2.0)
    assert len(sus) == 1 and sus[0]["image_id"] == "img2" and len(sus[0]["reasons"]) == 2
    bias = analytics.position_bias(ROWS, 5)
    assert bias["chance"] == 0.2 and math.isclose(bias["top_kept"], 1 / 6)


def test_labeller_summary_lists_labellers_without_rankings():
    queues = {"a": {"name": "A", "done": 3, "total": 10}, "z": {"name": "Zed", "done": 0, "total": 10}}
    out = {r["labeller_id"]: r for r in analytics.labeller_summary(ROWS, queues, 2.0)}
    assert out["a"]["suspicious"] == 1 and out["a"]["retest_pairs"] == 1
    assert out["z"]["done"] == 0 and math.isnan(out["z"]["loo_tau"]) and math.isnan(out["z"]["median_s"])


def test_consensus_tiers_keep_ties():
    assert analytics.consensus_tiers([[0, 1, 2, 3, 4], [4, 3, 2, 1, 0]], 5) == [[0, 1, 2, 3, 4]]  # fully tied
    assert analytics.consensus_tiers([[0, 1, 2, 3, 4], [1, 0, 2, 3, 4]], 5) == [[0, 1], [2], [3], [4]]
    assert analytics.consensus_tiers([[2, 0, 1, 3, 4]], 5) == [[2], [0], [1], [3], [4]]
    out = {i["image_id"]: i for i in analytics.image_agreement(ROWS, 5)}
    assert out["img1"]["tiers"] == [[0], [1], [2], [3], [4]]


def _study(seed=0, careless=True):
    """Eight careful labellers ranking 60 photos around a shared truth (one ranking in 120
    matches the random card order by chance) and, optionally, one careless labeller: quick,
    often leaving the cards as shown."""
    rng = np.random.default_rng(seed)
    rows = []
    for img in range(60):
        truth = rng.permutation(5).tolist()
        for lab in range(9):
            initial = rng.permutation(5).tolist()
            if lab == 8:
                if not careless:
                    continue
                ranking = initial if rng.random() < 0.4 else rng.permutation(5).tolist()
                t = float(rng.uniform(0.5, 1.8))
            else:
                ranking = list(truth)
                i = int(rng.integers(0, 4))
                ranking[i], ranking[i + 1] = ranking[i + 1], ranking[i]  # a small disagreement
                t = 1.5 + float(np.exp(rng.normal(np.log(5.0), 0.5)))
            rows.append(row(f"l{lab}", f"img{img}", ranking, initial=initial, t=t))
    queues = {f"l{i}": {"name": f"L{i}", "done": 60, "total": 60} for i in range(9 if careless else 8)}
    return rows, queues


def test_only_the_careless_labeller_is_flagged_and_by_which_statistics():
    rows, queues = _study()
    out = {r["labeller_id"]: r for r in analytics.labeller_summary(rows, queues, fast_s=2.0)}
    assert {lab for lab, r in out.items() if r["flags"]} == {"l8"}
    flags = " | ".join(out["l8"]["flags"])
    assert "submissions under 2 s" in flags and "τ vs others" in flags and "kept the initial card order" in flags
    sus = analytics.suspicious(rows, fast_s=2.0)
    assert {s["labeller_id"] for s in sus} == {"l8"}


def test_a_careful_ranking_that_happens_to_match_the_card_order_is_no_alarm():
    rows, queues = _study(careless=False)
    rows[0]["ranking"] = list(rows[0]["initial_order"])  # a coincidence, at a normal pace
    assert analytics.suspicious(rows, fast_s=2.0) == []
    kept = analytics.kept_initial_order(rows)[rows[0]["labeller_id"]]
    assert kept["kept"] >= 1 and kept["p"] > analytics.KEPT_ORDER_P
    assert not any(r["flags"] for r in analytics.labeller_summary(rows, queues, fast_s=2.0))


def test_binomial_tail():
    assert analytics._binom_sf(0, 10, 0.3) == 1.0
    assert math.isclose(analytics._binom_sf(1, 10, 0.5), 1 - 0.5 ** 10)
    assert math.isclose(analytics._binom_sf(10, 10, 0.5), 0.5 ** 10)
    assert analytics._binom_sf(40, 2000, 1 / 120) < 1e-6 < analytics._binom_sf(17, 2000, 1 / 120)
