import itertools
import math

import choix
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dataset import plackett_luce as pl
from dataset.ranking import kendall_tau, ranking_from_scores


def brute_log_prob(s, ranking):
    """Textbook product of stage probabilities, one stage at a time."""
    remaining = list(range(len(s)))
    lp = 0.0
    for item in ranking:
        if item < 0:
            break
        lp += s[item] - math.log(sum(math.exp(s[j]) for j in remaining))
        remaining.remove(item)
    return lp


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_probabilities_of_all_rankings_sum_to_one(n):
    rng = np.random.default_rng(n)
    s = rng.normal(scale=2.0, size=n)
    perms = np.array(list(itertools.permutations(range(n))))
    assert np.exp(pl.log_likelihood(s[None], perms)).sum() == pytest.approx(1.0, abs=1e-12)
    # and top-2 prefixes sum to one too (unranked items stay in the denominators)
    prefixes = np.array([list(p) + [-1] * (n - 2) for p in itertools.permutations(range(n), 2)])
    assert np.exp(pl.log_likelihood(s[None], prefixes)).sum() == pytest.approx(1.0, abs=1e-12)


def test_log_likelihood_matches_textbook_product():
    rng = np.random.default_rng(1)
    for _ in range(20):
        s = rng.normal(size=5)
        r = rng.permutation(5)
        assert pl.log_likelihood(s, r) == pytest.approx(brute_log_prob(s, r))
        top = np.concatenate([r[:2], [-1, -1, -1]])
        assert pl.log_likelihood(s, top) == pytest.approx(brute_log_prob(s, top))


def test_numpy_and_torch_agree_and_stay_exact_at_huge_spreads():
    rng = np.random.default_rng(2)
    rankings = np.argsort(rng.random((64, 3, 5)), axis=-1)
    for spread in (1.0, 100.0, 1e4, 1e6):
        s64 = rng.normal(size=(64, 5))
        s64 = s64 / np.ptp(s64, axis=1, keepdims=True) * spread
        s32 = torch.tensor(s64, dtype=torch.float32)
        exact = -pl.log_likelihood(s32.double().numpy()[:, None, :], rankings)  # same inputs, float64
        got = pl.nll_loss(s32, torch.from_numpy(rankings), reduction="none").double().numpy()
        assert np.all(np.isfinite(got))
        # per ranking: float32 round-off of the score magnitude, nothing more
        ulp = 8 * np.finfo(np.float32).eps * np.abs(s64).max()
        assert np.all(np.abs(got - exact) <= 1e-5 * np.abs(exact) + ulp), spread
        # over the batch (what training sees): relative error < 1e-5
        assert abs(got.mean() - exact.mean()) / abs(exact.mean()) < 1e-5, spread


def test_mixed_spreads_in_one_batch():
    s = torch.tensor([[0.0, 1.0, 2.0, 3.0, 4.0], [0.0, 5e3, -5e3, 1.0, 2.0]], dtype=torch.float32)
    r = torch.tensor([[4, 3, 2, 1, 0], [2, 0, 3, 4, 1]])
    exact = -pl.log_likelihood(s.double().numpy(), r.numpy())
    got = pl.nll_loss(s, r, reduction="none").double().numpy()
    np.testing.assert_allclose(got, exact, rtol=1e-6)


def test_gradients_match_finite_differences():
    rng = np.random.default_rng(3)
    scores = torch.tensor(rng.normal(size=(4, 5)), dtype=torch.float64, requires_grad=True)
    rankings = torch.from_numpy(np.argsort(rng.random((4, 3, 5)), axis=-1))
    rankings[0, 1, 2:] = -1  # a top-2 ranking
    mask = torch.tensor([[1, 1, 0], [1, 1, 1], [1, 0, 0], [1, 1, 1]], dtype=torch.bool)
    assert torch.autograd.gradcheck(lambda s: pl.nll_loss(s, rankings, mask), (scores,))
    wide = (scores.detach() * 400).requires_grad_(True)  # exercises the per-stage path
    assert torch.autograd.gradcheck(lambda s: pl.nll_loss(s, rankings, mask), (wide,))


def test_mask_and_reductions():
    s = torch.randn(3, 5)
    r = torch.stack([torch.randperm(5) for _ in range(6)]).view(3, 2, 5)
    mask = torch.tensor([[True, False], [True, True], [False, True]])
    junk = r.clone()
    junk[0, 1] = torch.tensor([9, 9, 9, 9, 9])  # masked rankings may hold anything
    per = pl.nll_loss(s, junk, mask, reduction="none")
    assert per[0, 1] == 0 and per[2, 0] == 0
    assert pl.nll_loss(s, junk, mask, reduction="sum") == pytest.approx(float(per.sum()))
    assert pl.nll_loss(s, junk, mask) == pytest.approx(float(per.sum() / 4))
    single = pl.nll_loss(s, r[:, 0])
    assert single.shape == ()


@pytest.mark.parametrize(
    "scores, rankings, message",
    [
        (torch.zeros(5), torch.arange(5), "scores must be"),
        (torch.zeros(2, 5), torch.zeros(3, 5, dtype=torch.long), "rankings must be"),
        (torch.zeros(1, 5), torch.tensor([[0, 1, 2, 3, 7]]), "outside 0..4"),
        (torch.zeros(1, 5), torch.full((1, 5), -1), "all padding"),
    ],
)
def test_bad_loss_inputs(scores, rankings, message):
    with pytest.raises(ValueError, match=message):
        pl.nll_loss(scores, rankings)
    with pytest.raises(ValueError, match="reduction"):
        pl.nll_loss(torch.zeros(1, 5), torch.arange(5)[None], reduction="avg")


def test_fit_agrees_with_choix():
    rng = np.random.default_rng(4)
    for trial in range(5):
        true = rng.normal(scale=1.5, size=5)
        rankings = pl.sample(true, rng=rng, size=11)
        ours = pl.fit(rankings, 5, prior=0.01)
        ref = choix.opt_rankings(5, [list(r) for r in rankings], alpha=0.01)
        np.testing.assert_allclose(ours, ref - ref.mean(), atol=1e-4, err_msg=f"trial {trial}")
        assert abs(ours.mean()) < 1e-12


def test_fit_recovers_true_worths_and_stays_finite():
    rng = np.random.default_rng(5)
    true = np.array([2.0, 1.0, 0.0, -1.0, -2.0])
    est = pl.fit(pl.sample(true, rng=rng, size=4000), 5, prior=1e-4)
    np.testing.assert_allclose(est, true - true.mean(), atol=0.1)
    always_last = np.array([[0, 1, 2, 3, 4]] * 11)
    est = pl.fit(always_last, 5)
    assert np.all(np.isfinite(est)) and np.all(np.diff(est) < 0)
    assert np.array_equal(pl.fit(np.zeros((0, 5), dtype=int), 5), np.zeros(5))


def test_fit_handles_top_k():
    rng = np.random.default_rng(6)
    true = np.array([1.5, 0.5, 0.0, -0.5, -1.5])
    full = pl.sample(true, rng=rng, size=3000)
    top2 = np.concatenate([full[:, :2], -np.ones((3000, 3), dtype=int)], axis=1)
    np.testing.assert_allclose(pl.fit(top2, 5, prior=1e-4), true - true.mean(), atol=0.15)


def test_sampling_frequencies_match_probabilities():
    rng = np.random.default_rng(7)
    s = np.array([1.0, 0.0, -1.0])
    draws = pl.sample(s, rng=rng, size=40000)
    perms = list(itertools.permutations(range(3)))
    for p in perms:
        freq = np.mean(np.all(draws == np.array(p), axis=1))
        assert freq == pytest.approx(pl.ranking_probability(s, p), abs=0.01)
    assert pl.sample(s, k=2, rng=0).shape == (2,)
    np.testing.assert_allclose(pl.top1_probabilities(s), np.exp(s) / np.exp(s).sum())


def test_kl_divergence_exact():
    rng = np.random.default_rng(8)
    p, q = rng.normal(size=4), rng.normal(size=4)
    perms = list(itertools.permutations(range(4)))
    brute = sum(math.exp(brute_log_prob(p, r)) * (brute_log_prob(p, r) - brute_log_prob(q, r)) for r in perms)
    assert pl.kl_divergence(p, q) == pytest.approx(brute)
    assert pl.kl_divergence(p, p + 3.0) == pytest.approx(0.0, abs=1e-12)
    assert pl.kl_divergence(np.stack([p, q]), q).shape == (2,)
    with pytest.raises(ValueError, match="n <= 8"):
        pl.kl_divergence(np.zeros(9), np.zeros(9))


finite = st.floats(-20, 20, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(st.lists(finite, min_size=5, max_size=5), st.permutations(range(5)), st.permutations(range(5)), finite)
def test_invariances(scores, ranking, relabel, shift):
    s = np.array(scores)
    r = np.array(ranking)
    relabel = np.array(relabel)
    lp = pl.log_likelihood(s, r)
    # adding a constant to every log-worth changes nothing
    assert pl.log_likelihood(s + shift, r) == pytest.approx(lp, abs=1e-9)
    # renaming items (consistently in scores and ranking) changes nothing
    s2 = np.empty(5)
    s2[relabel] = s
    assert pl.log_likelihood(s2, relabel[r]) == pytest.approx(lp, abs=1e-9)
    t = pl.nll_loss(torch.tensor(s2[None]), torch.tensor(relabel[r][None]))
    assert float(t) == pytest.approx(-lp, abs=1e-9)


def test_learns_real_label_rankings(kebi):
    """A linear PL model trained with nll_loss on the KEBI 'vehicle' benchmark must beat
    the best constant ranking on held-out rows (the usual protocol reports Kendall tau)."""
    X, R = kebi("vehicle")
    rng = np.random.default_rng(0)
    idx = rng.permutation(len(X))
    test, train = idx[: len(X) // 5], idx[len(X) // 5 :]
    n = R.shape[1]
    torch.manual_seed(0)
    model = torch.nn.Linear(X.shape[1], n)
    opt = torch.optim.Adam(model.parameters(), lr=0.05)
    Xt, Rt = torch.from_numpy(X[train]), torch.from_numpy(R[train])
    first = None
    for _ in range(300):
        opt.zero_grad()
        loss = pl.nll_loss(model(Xt), Rt)
        loss.backward()
        opt.step()
        first = first if first is not None else float(loss.detach())
    assert float(loss.detach()) < first
    with torch.no_grad():
        pred = ranking_from_scores(model(torch.from_numpy(X[test])).numpy())
    tau_model = np.mean(kendall_tau(pred, R[test]))
    const = ranking_from_scores(pl.fit(R[train], n))
    tau_const = np.mean(kendall_tau(const, R[test]))
    assert tau_model > tau_const + 0.2, (tau_model, tau_const)
    assert pl.chance_nll(n) == pytest.approx(math.log(24))
