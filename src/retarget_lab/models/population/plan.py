"""How a group of batch-trained networks is cut into buckets: a cost model and a dynamic programme over it.

1. `train_population` groups networks by what cannot be padded away: depth, activation, optimiser, and the
   numbers of training and evaluation samples.
2. Inside a group, `plan_buckets` sorts networks by size and cuts them into buckets (`bucket.Bucket`): the
   cuts minimise the summed `bucket_cost`, which trades the work wasted on padding against the fixed cost of
   one more bucket per epoch.
"""

from __future__ import annotations

import numpy as np

# The fixed cost of one bucket per epoch (Python and array dispatch, ~20 array operations), expressed in
# multiply-adds of the matrix products: a bucket must save at least this much padding to be worth it.
BUCKET_OVERHEAD_MACS = 1e6
RUN_OVERHEAD_MACS = 1e5  # one more run (input matrix) in a bucket: two more products per epoch
ELEMENTWISE_MACS = 30  # one hidden unit on one row: ~8 elementwise passes (exp the dearest), in multiply-adds


def bucket_cost(dims, n_nets, in_rows, n_runs, rows: int, n_train: int):
    """Estimated cost of one bucket epoch in multiply-adds: layer 0 per run (in_rows: the networks' input
    sizes + 1, summed; forward on every row, the gradient on the training rows), the later layers padded to
    `dims` (forward, weight gradient, delta back), the elementwise passes over the hidden units, and the
    fixed costs of the bucket and of each run. Works elementwise on arrays (dims: one per layer size)."""
    c = [d + 1 for d in dims[1:-1]] + [dims[-1]]
    first = in_rows * c[0] * (rows + n_train)
    later = sum(a * b for a, b in zip(c[:-1], c[1:])) * (rows + 2 * n_train)
    elementwise = ELEMENTWISE_MACS * sum(c[:-1]) * rows
    return BUCKET_OVERHEAD_MACS + RUN_OVERHEAD_MACS * n_runs + first + n_nets * (later + elementwise)


def plan_buckets(sizes: list[list[int]], inputs: list[int], rows: int, n_train: int) -> list[list[int]]:
    """Cut networks of one group (same depth) into buckets: sort by size, then choose the contiguous cuts that
    minimise the summed `bucket_cost` (a dynamic programme, O(P^2), each step vectorised over the possible
    starts of the last bucket). inputs[k]: network k's input matrix; each bucket comes back sorted by it
    (networks sharing an input side by side)."""
    order = sorted(range(len(sizes)), key=lambda i: sizes[i][::-1])  # outputs first: regions stay together
    S = np.array([sizes[i] for i in order])
    best = np.zeros(len(order) + 1)  # best[j]: cost of the first j networks
    cut = [0] * (len(order) + 1)
    for j in range(1, len(order) + 1):
        # The last bucket is order[i:j]; row r of these arrays is i = j - 1 - r.
        dims = np.maximum.accumulate(S[j - 1 :: -1], axis=0)
        in_rows = np.cumsum(S[j - 1 :: -1, 0] + 1)
        runs, seen = [], set()
        for i in range(j - 1, -1, -1):
            seen.add(inputs[order[i]])
            runs.append(len(seen))
        cost = best[j - 1 :: -1] + bucket_cost(dims.T, np.arange(1, j + 1), in_rows, np.array(runs), rows, n_train)
        r = int(np.argmin(cost))
        best[j], cut[j] = cost[r], j - 1 - r
    buckets, j = [], len(order)
    while j > 0:
        buckets.append(sorted(order[cut[j] : j], key=lambda k: inputs[k]))
        j = cut[j]
    return buckets[::-1]
