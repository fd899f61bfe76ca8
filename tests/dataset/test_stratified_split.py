from collections import Counter

import pytest

from dataset.splits import assign_splits, assign_splits_stratified


def test_every_stratum_reaches_every_split():
    # six shapes x four objects: a plain shuffle easily leaves a shape out of training
    strata = {f"{shape}_{i}": shape for shape in "ABCDEF" for i in range(4)}
    out = assign_splits_stratified(strata, train=0.5, seed=0)
    assert set(out) == set(strata)
    for shape in "ABCDEF":
        got = Counter(out[g] for g in strata if strata[g] == shape)
        assert got == {"train": 2, "validation": 1, "test": 1}, (shape, got)
    assert assign_splits_stratified(strata, train=0.5, seed=0) == out  # deterministic
    assert assign_splits_stratified(strata, train=0.5, seed=1) != out  # the seed matters


def test_small_strata_still_fill_every_split():
    strata = {"a": "x", "b": "y", "c": "z", "d": "w"}  # one group per stratum
    out = assign_splits_stratified(strata, train=0.5, seed=3)
    assert set(out.values()) == {"train", "validation", "test"}


def test_proportions_follow_the_fractions():
    strata = {f"g{i}": str(i % 3) for i in range(60)}
    got = Counter(assign_splits_stratified(strata, train=0.8, validation=0.1, seed=0).values())
    assert got == {"train": 48, "validation": 6, "test": 6}
    plain = Counter(assign_splits(strata, 0.8, 0.1, seed=0).values())
    assert plain == got


def test_bad_fractions():
    with pytest.raises(ValueError, match="train fraction"):
        assign_splits_stratified({"a": "x"}, train=1.5)
