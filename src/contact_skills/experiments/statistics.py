"""The statistics the report reads its rows with: the Wilson interval of a success rate,
Newcombe's interval of the difference of two, and the exact sign test of two rows paired trial
by trial (trial ``i`` is alike in every condition)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["difference_interval", "paired_counts", "paired_trials", "sign_test", "wilson"]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of ``k`` successes in ``n`` trials."""
    if n <= 0:
        return float("nan"), float("nan")
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def difference_interval(k1: int, n1: int, k2: int, n2: int,
                        z: float = 1.96) -> tuple[float, float]:
    """95 % interval of the difference of two success rates, ``k1/n1 - k2/n2``: Newcombe's
    hybrid score interval from the two :func:`wilson` intervals (Newcombe 1998, *Statistics in
    Medicine* 17, method 10). Unpaired, so conservative for rates on the same trials."""
    if n1 <= 0 or n2 <= 0:
        return float("nan"), float("nan")
    p1, p2 = k1 / n1, k2 / n2
    (l1, u1), (l2, u2) = wilson(k1, n1, z), wilson(k2, n2, z)
    d = p1 - p2
    return (d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2),
            d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2))


def paired_counts(a: Sequence[bool], b: Sequence[bool]) -> tuple[int, int, int]:
    """Of the trial pairs ``(a[i], b[i])``, how many only ``a`` succeeded in, how many only
    ``b``, and how many pairs there are."""
    if len(a) != len(b):
        raise ValueError(f"paired trials need equal lengths, got {len(a)} and {len(b)}")
    a_only = sum(x and not y for x, y in zip(a, b, strict=True))
    b_only = sum(y and not x for x, y in zip(a, b, strict=True))
    return a_only, b_only, len(a)


def paired_trials(a: Mapping[str, Any], b: Mapping[str, Any]) -> tuple[list[bool], list[bool]]:
    """Two rows' trial successes, paired: trial ``i`` of a demonstration in ``a`` with trial
    ``i`` of the same demonstration in ``b``. A row's ``trial_successes`` run in the order of its
    ``per_demo`` blocks; a SAC row has one block per training seed and demonstration, each paired
    with the baseline's block of that demonstration, and a demonstration the baseline did not run
    on (``baseline_demos``) is left out. Empty if either row lacks its trials' successes."""
    def blocks(row: Mapping[str, Any]) -> list[tuple[int, list[bool]]]:
        flags, out, i = list(row.get("trial_successes", ())), [], 0
        for d in row.get("per_demo", ()):
            out.append((d["demo_seed"], flags[i:i + d["n"]]))
            i += d["n"]
        return out if flags and i == len(flags) else []

    theirs = dict(blocks(b))
    pairs = [(mine, theirs[demo]) for demo, mine in blocks(a)
             if len(theirs.get(demo, ())) == len(mine)]
    return ([x for mine, _ in pairs for x in mine], [y for _, other in pairs for y in other])


def sign_test(a_only: int, b_only: int) -> float:
    """Exact two-sided sign test (McNemar's exact test) of the discordant pairs: the chance of a
    split at least this uneven if either side were as likely to win each pair."""
    n, m = a_only + b_only, min(a_only, b_only)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(m + 1)) / 2 ** n)
