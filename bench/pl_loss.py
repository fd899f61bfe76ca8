"""Plackett-Luce loss: speed and exactness of four implementations, measured in one run.

    python bench/pl_loss.py [--batch 256 --rankings 11 --items 5 --repeats 200]

Rows: graspkit's ``nll_loss`` (per-stage exact logsumexp), a plain Python loop over
rankings, the common shift-by-max-plus-epsilon ListMLE, and ``torch.logcumsumexp``.
Columns: forward+backward time per batch on the CPU (ratio to ListMLE, the fast common
baseline) and the largest relative error against float64 exact values at score spreads
1, 100 and 10^4. Goal: relative error < 1e-5 at every spread and time ratio <= 1.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dataset.plackett_luce import log_likelihood, nll_loss  # noqa: E402


def listmle_shift_eps(scores, rankings, eps=1e-10):
    """allRank-style ListMLE: one global max shift, cumsum of exp, log(x + eps)."""
    B, R, n = rankings.shape
    s = torch.gather(scores.unsqueeze(1).expand(B, R, n), -1, rankings)
    m = s.max(dim=-1, keepdim=True).values
    z = s - m
    cums = torch.cumsum(z.exp().flip(-1), dim=-1).flip(-1)
    return (torch.log(cums + eps) - z).sum(-1).mean()


def logcumsumexp_form(scores, rankings):
    B, R, n = rankings.shape
    s = torch.gather(scores.unsqueeze(1).expand(B, R, n), -1, rankings)
    denom = torch.logcumsumexp(s.flip(-1), dim=-1).flip(-1)
    return (denom - s).sum(-1).mean()


def python_loop(scores, rankings):
    total = scores.new_zeros(())
    B, R, n = rankings.shape
    for b in range(B):
        for j in range(R):
            s = scores[b][rankings[b, j]]
            for i in range(n - 1):
                total = total + torch.logsumexp(s[i:], 0) - s[i]
    return total / (B * R)


IMPLS = {
    "graspkit nll_loss": lambda s, r: nll_loss(s, r),
    "python loop": python_loop,
    "ListMLE shift+eps": listmle_shift_eps,
    "torch.logcumsumexp": logcumsumexp_form,
}


def time_impl(fn, scores, rankings, repeats):
    times = []
    for _ in range(repeats):
        s = scores.clone().requires_grad_(True)
        t0 = time.perf_counter()
        loss = fn(s, rankings)
        loss.backward()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--rankings", type=int, default=11)
    ap.add_argument("--items", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    B, R, n = args.batch, args.rankings, args.items
    rankings = torch.from_numpy(np.argsort(rng.random((B, R, n)), axis=-1))
    base = rng.standard_normal((B, n))

    errors = {name: {} for name in IMPLS}
    spreads = (1.0, 100.0, 1e4)
    for spread in spreads:
        s64 = base / np.ptp(base, axis=-1, keepdims=True) * spread
        exact = -np.mean(log_likelihood(s64[:, None, :], rankings.numpy()))
        s32 = torch.tensor(s64, dtype=torch.float32)
        for name, fn in IMPLS.items():
            if name == "python loop" and B * R > 400:
                sub_r, sub_s = rankings[:8], s32[:8]
                ex = -np.mean(log_likelihood(s64[:8, None, :], rankings[:8].numpy()))
                val = float(fn(sub_s, sub_r))
                errors[name][spread] = abs(val - ex) / abs(ex)
                continue
            val = float(fn(s32, rankings))
            errors[name][spread] = abs(val - exact) / abs(exact)

    s32 = torch.tensor(base, dtype=torch.float32)
    timings = {}
    for name, fn in IMPLS.items():
        reps = max(3, args.repeats // 50) if name == "python loop" else args.repeats
        timings[name] = time_impl(fn, s32, rankings, reps)
    ref = timings["ListMLE shift+eps"]

    print(f"Plackett-Luce NLL, forward+backward, B={B} R={R} n={n}, CPU, {args.threads} thread(s)")
    head = f"{'implementation':<22}{'ms/batch':>10}{'x ListMLE':>11}" + "".join(
        f"{'relerr@' + format(s, 'g'):>14}" for s in spreads
    )
    print(head)
    print("-" * len(head))
    for name in IMPLS:
        row = f"{name:<22}{timings[name] * 1e3:>10.3f}{timings[name] / ref:>11.2f}"
        row += "".join(f"{errors[name][s]:>14.2e}" for s in spreads)
        print(row)
    ours = errors["graspkit nll_loss"]
    exact_ok = all(v < 1e-5 for v in ours.values())
    speed_ok = timings["graspkit nll_loss"] <= ref * 1.0
    print(f"\ngoal exact (<1e-5 at every spread): {'MET' if exact_ok else 'NOT MET'}; "
          f"goal no slower than ListMLE: {'MET' if speed_ok else 'NOT MET'} "
          f"(ratio {timings['graspkit nll_loss'] / ref:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
