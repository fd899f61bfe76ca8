"""Split assignment by group (object or session): pure functions, no I/O.

Whole groups go to one split so no object is seen in training and tested on. The order is a
seeded hash of each group id (a shuffle that does not depend on NumPy's generator), and the
sizes are exact counts from the fractions, so the same objects and seed always give the
same splits.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable

SPLITS = ("train", "validation", "test")


def stable_hash(*parts: object, bits: int = 63) -> int:
    """A platform-independent integer hash of ``parts`` (used for seeds and shuffles)."""
    h = hashlib.blake2b("\x1f".join(str(p) for p in parts).encode(), digest_size=8).digest()
    return int.from_bytes(h, "big") & ((1 << bits) - 1)


def split_sizes(n: int, train: float, validation: float) -> tuple[int, int, int]:
    """Group counts per split. Every split with a positive fraction gets at least one group
    when there are enough groups (3+), taken from the largest split."""
    if not 0 < train <= 1:
        raise ValueError(f"--split (train fraction) must be in (0, 1], got {train}")
    if not 0 <= validation <= 1 - train + 1e-9:
        raise ValueError(
            f"validation fraction {validation} must be in [0, {1 - train:.3f}] (what --split leaves)"
        )
    test = max(0.0, 1.0 - train - validation)
    sizes = [round(n * train), round(n * validation), 0]
    sizes[1] = min(sizes[1], n - sizes[0])
    sizes[2] = n - sizes[0] - sizes[1]
    fracs = (train, validation, test)
    if n >= 3:
        for i in (1, 2):
            if fracs[i] > 1e-9 and sizes[i] == 0:
                j = max(range(3), key=lambda k: sizes[k])
                sizes[j] -= 1
                sizes[i] += 1
    if n >= 1 and sizes[0] == 0:
        j = max(range(3), key=lambda k: sizes[k])
        sizes[j] -= 1
        sizes[0] += 1
    return sizes[0], sizes[1], sizes[2]


def assign_splits(
    groups: Iterable[str], train: float = 0.8, validation: float | None = None, seed: int = 0
) -> dict[str, str]:
    """``{group: split}``; ``validation`` defaults to half of what ``train`` leaves."""
    uniq = sorted(set(groups))
    if validation is None:
        validation = (1.0 - train) / 2
    n_train, n_val, _n_test = split_sizes(len(uniq), train, validation)
    order = sorted(uniq, key=lambda g: (stable_hash("split", seed, g), g))
    out = {}
    for i, g in enumerate(order):
        out[g] = SPLITS[0] if i < n_train else SPLITS[1] if i < n_train + n_val else SPLITS[2]
    return out


def assign_splits_stratified(
    strata: dict[str, str], train: float = 0.8, validation: float | None = None, seed: int = 0
) -> dict[str, str]:
    """``{group: split}`` with every stratum spread over the splits in proportion.

    ``strata`` maps each group (object) to a stratum, e.g. the grasp most labellers put
    first. A random split of a few dozen objects easily puts all boxes in validation and
    none in training; dealing each stratum's groups (in seeded-hash order) to the split
    whose share is furthest behind keeps every split representative. Ties go to the split
    furthest behind overall, so strata of one or two groups still fill validation and test.
    """
    if validation is None:
        validation = (1.0 - train) / 2
    split_sizes(max(len(strata), 1), train, validation)  # validates the fractions
    fracs = (train, validation, max(0.0, 1.0 - train - validation))
    total = [0, 0, 0]
    out: dict[str, str] = {}
    by_stratum: dict[str, list[str]] = {}
    for g, s in strata.items():
        by_stratum.setdefault(str(s), []).append(g)
    for stratum in sorted(by_stratum, key=lambda s: (stable_hash("stratum", seed, s), s)):
        local = [0, 0, 0]
        members = sorted(by_stratum[stratum], key=lambda g: (stable_hash("split", seed, g), g))
        for i, g in enumerate(members):
            def key(k: int, i: int = i, local: list[int] = local) -> tuple[float, float]:
                n_global = sum(total) + 1
                return (fracs[k] * (i + 1) - local[k], fracs[k] * n_global - total[k])

            k = max((k for k in range(3) if fracs[k] > 1e-9), key=key)
            local[k] += 1
            total[k] += 1
            out[g] = SPLITS[k]
    # with 3+ groups, every split that should exist gets at least one group
    if len(out) >= 3:
        for k in (1, 2, 0):
            if fracs[k] > 1e-9 and total[k] == 0:
                donor = max(range(3), key=lambda j: total[j])
                g = sorted((g for g, s in out.items() if s == SPLITS[donor]),
                           key=lambda g: (stable_hash("move", seed, g), g))[0]
                out[g] = SPLITS[k]
                total[donor] -= 1
                total[k] += 1
    return out
