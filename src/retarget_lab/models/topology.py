"""Hidden-layer sizes: Huang's (2003) two-layer topology and the paper's shrinking search (section 5.3)."""

from __future__ import annotations

import math


def _round(x: float) -> int:
    return max(1, math.floor(x + 0.5))  # nearest, halves up (not Python's banker's rounding), at least 1


def huang_topology(n_outputs: int, n_samples: int) -> tuple[int, int]:
    """Huang (2003): a two-hidden-layer network with m outputs can learn n samples with
    sqrt((m + 2) n) + 2 sqrt(n / (m + 2)) nodes in the first and m sqrt(n / (m + 2)) in the second layer."""
    m, n = n_outputs, n_samples
    if m < 1 or n < 1:
        raise ValueError(f"huang_topology needs n_outputs >= 1 and n_samples >= 1, got {m} and {n}")
    first = math.sqrt((m + 2) * n) + 2 * math.sqrt(n / (m + 2))
    second = m * math.sqrt(n / (m + 2))
    return _round(first), _round(second)


def shrink_topologies(start: tuple[int, ...], step: int = 5, min_size: int = 5) -> list[tuple[int, ...]]:
    """The paper's search: start from `start` (Huang's sizes) and shrink each layer in steps of `step`.

    Layer sizes run start[i], start[i] - step, ... down to `min_size` (a start below min_size is kept as is).
    Returns every two-layer (a, b) in that grid, then every single-layer (a,), largest first, without
    duplicates. E.g. start (25, 25) gives 25 two-layer and 5 one-layer networks, the paper's
    "approximately 30 ANNs per region"; its chosen (10, 10), (15, 10) and (25,) suggest start sizes
    rounded to multiples of 5.
    """
    if not 1 <= len(start) <= 2 or step < 1:
        raise ValueError(f"shrink_topologies needs a 1- or 2-layer start and step >= 1, got {start}, {step}")

    def sizes(s: int) -> list[int]:
        return list(range(s, min_size - 1, -step)) or [s]

    firsts = sizes(start[0])
    two = [(a, b) for a in firsts for b in sizes(start[1])] if len(start) == 2 else []
    return list(dict.fromkeys([*two, *((a,) for a in firsts)]))
