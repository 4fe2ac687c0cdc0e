"""Fisher's exact test by hand: the independent reference for the statistics tests."""

from __future__ import annotations

import math


def fisher_by_hand(a: int, n1: int, c: int, n2: int) -> float:
    """Two-sided: the hypergeometric probabilities of all tables no more likely than this one."""
    hits, total = a + c, n1 + n2

    def prob(k: int) -> float:
        return math.comb(n1, k) * math.comb(n2, hits - k) / math.comb(total, hits)

    observed = prob(a)
    support = range(max(0, hits - n2), min(n1, hits) + 1)
    return sum(prob(k) for k in support if prob(k) <= observed * (1 + 1e-7))
