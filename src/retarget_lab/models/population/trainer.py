"""Train a whole population of small MLPs at once (the paper's ANN search): `train_population`.

Every network is the one `ANNRegressor` would train with the same hyper-parameters and seed: the same initial
weights (`init_weights`), the same loss, the same SGD or Adam step, the same per-epoch curves.

`trainer="online"` networks (PyBrain's per-sample backprop) are trained four at a time by the compiled lanes
kernel of `models.online` (networks with the same seed, rows, layer sizes but the inputs, activation and epoch
limit: one network per SIMD lane, each lane doing exactly what `ANNRegressor(trainer="online")`'s kernel does),
so they are bit-identical to the same networks trained alone; `workers` threads train different groups side
by side (the kernel releases the GIL). Each network has its own sample orders, from its own seed
(`epoch_orders`); networks with the same seed and number of training rows share them. The rest of this
docstring is about `trainer="batch"` networks, whose arithmetic is arranged differently from ANNRegressor's
(to 1e-5, not bitwise):

How the networks are batched, top to bottom:
1. Networks are grouped by what cannot be padded away, and each group is cut into buckets (`plan`).
2. A bucket is one batched network (`bucket.Bucket`) on one array backend (`backend`: numpy, or torch for
   CUDA); padding never changes what a network computes.
3. Each bucket runs all its epochs (or, with a callback, all those up to the callback's next epoch) before
   the next bucket starts: its arrays stay in the caches.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial

import numpy as np

from retarget_lab.checks import check_epoch_memory
from retarget_lab.errors import RetargetError
from retarget_lab.models.ann import PAPER_ANN, ANNRegressor, init_weights
from retarget_lab.models.online import LANES, OnlineLanes, epoch_orders
from retarget_lab.models.population.backend import array_backend
from retarget_lab.models.population.bucket import Bucket
from retarget_lab.models.population.plan import plan_buckets

# callback(epoch, train_mse (P,), {eval name: mse (P,)}) -> networks to stop (bool (P,)) or None.
# Entries of networks that are no longer training are NaN.
PopulationCallback = Callable[[int, np.ndarray, dict[str, np.ndarray]], "np.ndarray | None"]


@dataclass(frozen=True)
class NetSpec:
    """One network of the population: `ANNRegressor`'s hyper-parameters (hidden is a tuple of sizes here).
    `epochs` None trains for train_population's `epochs`. The defaults are those of the full-batch search
    (not ANNRegressor()'s); the paper's PyBrain setup is trainer="online", init="pybrain"."""

    hidden: tuple[int, ...]
    activation: str = "sigmoid"
    optimizer: str = "sgd"
    learning_rate: float = 0.01
    loss_reduction: str = "sum"
    init: str = "uniform"
    seed: int = 0
    epochs: int | None = None
    trainer: str = "batch"

    @classmethod
    def paper(cls, hidden: Sequence[int], **overrides) -> NetSpec:
        """The paper's preset (`PAPER_ANN`: online, pybrain init, SGD at 0.01) for these hidden layers."""
        preset = {k: v for k, v in PAPER_ANN.items() if k not in ("hidden", "epochs")}
        return cls(tuple(hidden), **{**preset, **overrides})


@dataclass
class PopulationResult:
    """A trained network: weights as ANNRegressor stores them ((in, out) and (out,) float64 arrays), the train
    MSE after every epoch, each eval set's MSE after every epoch, and why it stopped: "epochs", "callback"
    or "diverged" (the curves then end before the epoch whose train MSE was not finite). pass_curve: online
    networks only, the MSE seen during each epoch's pass (ANNRegressor's pass_curve_)."""

    spec: NetSpec
    coefs: list[np.ndarray]
    intercepts: list[np.ndarray]
    train_curve: np.ndarray
    eval_curves: dict[str, np.ndarray]
    stop_reason: str
    y_ndim: int = 2
    pass_curve: np.ndarray | None = None

    @property
    def n_epochs_trained(self) -> int:
        return len(self.train_curve)

    def to_estimator(self) -> ANNRegressor:
        """A fitted ANNRegressor holding these weights and curves (predict, save, use in a Retargeter)."""
        s = self.spec
        est = ANNRegressor(
            hidden=s.hidden, activation=s.activation, trainer=s.trainer, optimizer=s.optimizer,
            learning_rate=s.learning_rate, epochs=len(self.train_curve), loss_reduction=s.loss_reduction,
            init=s.init, seed=s.seed,
        )  # fmt: skip
        est.hidden_layers_ = tuple(s.hidden)
        est.coefs_ = [w.copy() for w in self.coefs]
        est.intercepts_ = [b.copy() for b in self.intercepts]
        est.train_curve_ = self.train_curve.copy()
        est.eval_curves_ = {k: v.copy() for k, v in self.eval_curves.items()}
        est.eval_curve_ = next(iter(est.eval_curves_.values()), None)
        est.n_epochs_trained_ = len(self.train_curve)
        est.pass_curve_ = None if self.pass_curve is None else self.pass_curve.copy()
        est.n_features_in_ = self.coefs[0].shape[0]
        est.y_ndim_ = self.y_ndim
        return est

    def predict(self, X) -> np.ndarray:
        return self.to_estimator().predict(X)


# ------------------------------------------------------------------------------------------ the trainer
def _per_spec(value, n: int, where: str) -> list:
    """One array shared by every spec, or a sequence with one array per spec."""
    if isinstance(value, np.ndarray) or not isinstance(value, Sequence):
        return [value] * n
    if len(value) != n:
        raise RetargetError(where, f"needs one array per network ({n}), got {len(value)}")
    return list(value)


def _check_data(X, Y, where: str) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    Y = Y.reshape(len(Y), -1) if Y.ndim == 1 else Y
    if X.ndim != 2 or Y.ndim != 2 or len(X) != len(Y) or len(X) == 0:
        raise RetargetError(where, f"needs X (n, d) and Y (n, m) with the same n >= 1, got {X.shape}, {Y.shape}")
    if not (np.isfinite(X).all() and np.isfinite(Y).all()):
        raise RetargetError(where, "contains NaN or infinite values")
    return X, Y


def _check_spec(spec: NetSpec, epochs: int, device: str) -> None:
    ANNRegressor(
        hidden=spec.hidden,
        activation=spec.activation,
        trainer=spec.trainer,
        optimizer=spec.optimizer,
        learning_rate=spec.learning_rate,
        epochs=spec.epochs or epochs,
        loss_reduction=spec.loss_reduction,
        init=spec.init,
        seed=spec.seed,
    ).check_params()  # the same checks and messages as a single network
    if isinstance(spec.hidden, str):
        raise RetargetError("model.hidden", f"a population needs explicit layer sizes, got {spec.hidden!r}")
    if spec.trainer == "online" and device != "cpu":
        raise RetargetError("model.device", "the online trainer runs on the CPU only")


def _check_epoch_memory(epochs: int, lane_groups: dict[tuple, list[int]], n_nets: int, n_evals: int) -> None:
    """The population's arrays that grow with the epochs, against the memory budget before any is allocated:
    the sample orders of each (seed, rows) its online lanes share, and the curves (train and each eval split) of
    every network and of every lane block (`OnlineLanes` keeps LANES columns)."""
    rows = {(key[0], key[1] - sum(key[2])) for key in lane_groups}
    blocks = sum(-(-len(members) // LANES) for members in lane_groups.values())
    check_epoch_memory(epochs, sum(n for _, n in rows), (n_evals + 1) * (2 * n_nets + LANES * blocks))


@dataclass(frozen=True)
class Population:
    """The checked population, what every training step reads: the networks (`specs`, defaults filled in), the
    eval-set names, each network's rows (its training rows, then each eval set's: one forward pass computes
    them all) and their counts, which input matrix each network has (networks with the same input rows, one
    region and PCA variance say, share layer 0's products), each network's epoch limit and its targets' ndim."""

    specs: list[NetSpec]
    names: list[str]
    data: list[tuple[np.ndarray, np.ndarray]]
    sizes: list[tuple[int, ...]]  # per network: (training rows, rows of each eval set)
    inputs: list[int]
    limits: np.ndarray
    y_ndim: list[int]

    @property
    def epochs(self) -> int:
        """The epochs the longest network trains (the curves' length)."""
        return int(self.limits.max()) if len(self.specs) else 0


@dataclass(frozen=True)
class TrainState:
    """The training's state, one entry per network, shared by the buckets, the online lanes and the callback;
    the arrays are updated in place (each network's entries by the one job that trains it).
    curves: [train, *evals] x epoch x network, NaN where a network did not train; trained: epochs completed
    with a finite train MSE; reason: why it stopped ("epochs", "callback", "diverged"); active: still training;
    limits: each network's own epoch limit."""

    curves: np.ndarray
    trained: np.ndarray
    reason: np.ndarray
    active: np.ndarray
    limits: np.ndarray

    @classmethod
    def start(cls, population: Population) -> TrainState:
        P = len(population.specs)
        return cls(
            curves=np.full((1 + len(population.names), population.epochs, P), np.nan),
            trained=np.zeros(P, dtype=int),
            reason=np.array(["epochs"] * P, dtype=object),
            active=np.ones(P, dtype=bool),
            limits=population.limits,
        )


# ------------------------------------------------------------------------------------------ the training steps
def _run_epochs(bucket: Bucket, epochs: range, state: TrainState) -> None:
    """Train `bucket` through `epochs`, recording its curves; networks that diverge (train MSE not finite) or
    reach their own epoch limit stop (their weights freeze, their curves stay NaN from there)."""
    ids, curves, trained, active, limits = bucket.ids, state.curves, state.trained, state.active, state.limits
    first_limit = limits[ids].min()
    for t in epochs:
        act = active[ids]
        if not act.any():
            return
        now = bucket.epoch(t)
        if act.all() and t < first_limit and np.isfinite(now[0]).all():
            curves[:, t - 1, ids] = now  # the common case: nothing to decide
            trained[ids] = t
            continue
        now[:, ~act] = np.nan
        curves[:, t - 1, ids] = now
        diverged = act & ~np.isfinite(now[0])
        state.reason[ids[diverged]] = "diverged"
        act &= ~diverged
        trained[ids[act]] = t
        act &= limits[ids] > t
        active[ids] = act
        if not np.array_equal(bucket.active, act):
            bucket.set_active(act)


def _run_lanes(lanes: OnlineLanes, ids: list[int], epochs: range, state: TrainState) -> None:
    """Train online networks ids (lanes of `lanes`, one epoch limit) through `epochs` (1-based), as
    `_run_epochs` does a bucket: curves recorded, each stopped when it diverges (curves cut before that
    epoch), reaches its limit or was stopped (its weights then stay as they were)."""
    active = state.active
    for p, i in enumerate(ids):
        if not active[i]:
            lanes.stop(p)
    t0, t1 = epochs.start - 1, min(epochs.stop - 1, int(state.limits[ids[0]]))
    if not active[ids].any() or t1 <= t0:
        return
    ends = lanes.run(t0, t1)  # 0-based, per lane: epochs t0 .. end-1 had a finite train MSE
    for p, i in enumerate(ids):
        if not active[i]:
            continue
        end = int(ends[p])
        state.curves[:, t0:end, i] = lanes.curves[:, t0:end, p]
        state.trained[i] = end
        if end < t1:
            state.reason[i] = "diverged"
        if end < t1 or end >= state.limits[i]:
            active[i] = False


# ------------------------------------------------------------------------------------------ checking the inputs
def _checked_specs(specs: Sequence[NetSpec], epochs: int, device: str, workers: int) -> list[NetSpec]:
    if not (isinstance(workers, (int, np.integer)) and workers >= 1):
        raise RetargetError("workers", f"must be an integer >= 1, got {workers!r}")
    if not (isinstance(epochs, (int, np.integer)) and epochs >= 1):
        raise RetargetError("model.epochs", f"must be an integer >= 1, got {epochs!r}")
    specs = [NetSpec(**{**spec.__dict__, "hidden": tuple(spec.hidden)}) for spec in specs]
    for spec in specs:
        _check_spec(spec, epochs, device)
    return specs


def _checked_population(specs: list[NetSpec], X_train, Y_train, evals, epochs: int) -> Population:
    """Every network's data checked (shared or per network) and stacked: training rows, then each eval set's."""
    P, names = len(specs), list(evals or {})
    train = [
        _check_data(x, y, "X_train") for x, y in zip(_per_spec(X_train, P, "X_train"), _per_spec(Y_train, P, "Y_train"))
    ]
    evals_data = {
        name: [
            _check_data(x, y, f"evals.{name}")
            for x, y in zip(_per_spec(evals[name][0], P, f"evals.{name}"), _per_spec(evals[name][1], P, name))
        ]
        for name in names
    }
    data = []
    for i, (x, y) in enumerate(train):
        for name in names:
            xe, ye = evals_data[name][i]
            if xe.shape[1] != x.shape[1] or ye.shape[1] != y.shape[1]:
                raise RetargetError(f"evals.{name}", f"network {i}: eval data has other dimensions than X_train")
        data.append(
            (
                np.vstack([x, *(evals_data[n][i][0] for n in names)]),
                np.vstack([y, *(evals_data[n][i][1] for n in names)]),
            )
        )
    input_ids: dict[tuple, int] = {}
    return Population(
        specs=specs,
        names=names,
        data=data,
        sizes=[(len(train[i][0]), *(len(evals_data[n][i][0]) for n in names)) for i in range(P)],
        inputs=[input_ids.setdefault((x.shape, x.tobytes()), len(input_ids)) for x, _ in data],
        limits=np.array([spec.epochs or epochs for spec in specs]),
        y_ndim=[np.ndim(y) for y in _per_spec(Y_train, P, "Y_train")],
    )


# ------------------------------------------------------------------------------------------ the online lanes
def _lane_groups(pop: Population) -> dict[tuple, list[int]]:
    """Online networks that can share one lanes kernel: the same sample orders (seed and rows), layer sizes but
    the inputs, activation and epoch limit."""
    groups: dict[tuple, list[int]] = {}
    for i, spec in enumerate(pop.specs):
        if spec.trainer == "online":
            x, y = pop.data[i]
            key = (spec.seed, len(x), pop.sizes[i][1:], spec.hidden, y.shape[1], spec.activation, pop.limits[i])
            groups.setdefault(key, []).append(i)
    return groups


def _online_lanes(pop: Population, lane_groups: dict[tuple, list[int]]) -> list[tuple[OnlineLanes, list[int]]]:
    """LANES online networks at a time through one kernel (`OnlineLanes`); each lane is bit for bit the network
    trained alone. Networks with the same seed and training rows share their sample orders."""
    online: list[tuple[OnlineLanes, list[int]]] = []
    orders: dict[tuple[int, int], np.ndarray] = {}
    for (seed, rows, n_eval, *_), members in lane_groups.items():
        n = rows - sum(n_eval)
        if (seed, n) not in orders:
            orders[seed, n] = epoch_orders(seed, n, pop.epochs)
        for a in range(0, len(members), LANES):
            ids = members[a : a + LANES]
            nets = []
            for i in ids:
                (x, y), spec = pop.data[i], pop.specs[i]
                coefs, intercepts = init_weights([x.shape[1], *spec.hidden, y.shape[1]], spec.init, spec.seed)
                nets.append(dict(coefs=coefs, intercepts=intercepts, learning_rate=spec.learning_rate, X=x, Y=y))
            lanes = OnlineLanes(nets, pop.specs[ids[0]].activation, orders[seed, n], n_eval, pop.epochs)
            online.append((lanes, ids))
    return online


# ------------------------------------------------------------------------------------------ the buckets
def _buckets(xp, pop: Population, skip: set[int]) -> list[Bucket]:
    """The batch networks (all but `skip`) grouped by what cannot be padded away, each group cut into buckets."""
    groups: dict[tuple, list[int]] = {}
    for i, spec in enumerate(pop.specs):
        if i not in skip:
            groups.setdefault((len(spec.hidden), spec.activation, spec.optimizer, pop.sizes[i]), []).append(i)
    buckets = []
    for (_, _, _, sizes), ids in groups.items():
        layer_sizes = [[pop.data[i][0].shape[1], *pop.specs[i].hidden, pop.data[i][1].shape[1]] for i in ids]
        for part in plan_buckets(layer_sizes, [pop.inputs[i] for i in ids], sum(sizes), sizes[0]):
            members, member_sizes = [ids[k] for k in part], [layer_sizes[k] for k in part]
            buckets.append(
                Bucket(xp, members, pop.specs, pop.data, pop.inputs, member_sizes, sizes[0], list(sizes[1:]))
            )
    return buckets


# ------------------------------------------------------------------------------------------ the epoch loop
def _due_epochs(callback, callback_epochs, epochs: int) -> list[int]:
    """The epochs at which the callback sees the population: all, or `callback_epochs`; none without one."""
    if callback is None:
        return []
    due = list(range(1, epochs + 1)) if callback_epochs is None else sorted({int(e) for e in callback_epochs})
    return [t for t in due if 1 <= t <= epochs]


def _call_back(callback: PopulationCallback, end: int, pop: Population, state: TrainState, buckets) -> None:
    """The callback sees the networks that trained epoch `end`; the ones it returns stop."""
    now = state.trained == end
    train_now = np.where(now, state.curves[0, end - 1], np.nan)
    evals_now = {n: np.where(now, state.curves[1 + k, end - 1], np.nan) for k, n in enumerate(pop.names)}
    stop = callback(end, train_now, evals_now)
    if stop is None:
        return
    stop = now & np.asarray(stop, dtype=bool)
    state.reason[stop] = "callback"
    state.active[stop] = False  # in place: the state object is frozen, its arrays are not
    for bucket in buckets:
        if not np.array_equal(bucket.active, state.active[bucket.ids]):
            bucket.set_active(state.active[bucket.ids])


def _train(jobs: list, pop: Population, state: TrainState, callback, due: list[int], workers: int, buckets) -> None:
    """Run the jobs (buckets and lanes) stretch by stretch, from one due epoch to the next.

    Between two epochs at which the callback is due, networks do not depend on each other, so each job runs
    that stretch of epochs alone and its arrays stay in the CPU caches (cycling through every bucket each epoch
    made the search ~1.5x slower); `workers` threads run the jobs side by side (numpy, BLAS and the online
    kernel release the GIL), dearest first so the stretch ends evenly. At a due epoch the callback sees the
    whole population."""
    # numpy's error state is per thread: the workers ignore overflow as xp.threads makes this thread do
    # (a saturating sigmoid overflows exp to inf and gives exactly 0; divergence is reported, not warned)
    quiet = partial(np.seterr, all="ignore")
    pool = ThreadPoolExecutor(workers, initializer=quiet) if workers > 1 and len(jobs) > 1 else None
    due_set, start = set(due), 0
    try:
        for end in sorted({*due, pop.epochs}):
            stretch = range(start + 1, end + 1)
            if pool is None:
                for job in jobs:
                    job(stretch, state)
            else:
                for future in [pool.submit(job, stretch, state) for job in jobs]:
                    future.result()
            if end in due_set and (state.trained == end).any():
                _call_back(callback, end, pop, state, buckets)
            start = end
            if not state.active.any():
                break
    finally:
        if pool is not None:
            pool.shutdown()


def _results(pop: Population, state: TrainState, buckets: list[Bucket], online: list) -> list[PopulationResult]:
    def result(i: int, weights: tuple, pass_curve: np.ndarray | None = None) -> PopulationResult:
        n = state.trained[i]  # the curves end where this network stopped
        return PopulationResult(
            spec=pop.specs[i],
            coefs=weights[0],
            intercepts=weights[1],
            train_curve=state.curves[0, :n, i].copy(),
            eval_curves={name: state.curves[1 + k, :n, i].copy() for k, name in enumerate(pop.names)},
            stop_reason=str(state.reason[i]),
            y_ndim=pop.y_ndim[i],
            pass_curve=pass_curve,
        )

    results: list[PopulationResult | None] = [None] * len(pop.specs)
    for bucket in buckets:
        for p, i in enumerate(bucket.ids):
            results[i] = result(i, bucket.weights(p))
    for lanes, ids in online:  # online networks also keep the MSE seen during each epoch's pass
        for p, i in enumerate(ids):
            results[i] = result(i, lanes.weights(p), lanes.pass_curve[: state.trained[i], p].copy())
    return results  # type: ignore[return-value]


def train_population(
    specs: Sequence[NetSpec],
    X_train,
    Y_train,
    evals: Mapping[str, tuple] | None = None,
    epochs: int = 1500,
    callback: PopulationCallback | None = None,
    callback_epochs: Sequence[int] | None = None,
    device: str = "cpu",
    backend: str | None = None,
    threads: int | None = 1,
    workers: int = 1,
) -> list[PopulationResult]:
    """Train every network of `specs` together; returns one PopulationResult per spec, in order.

    X_train / Y_train: one (n, d) / (n, m) array for all networks, or a list with one per spec (networks may
    differ in inputs and outputs, e.g. regions and PCA variances). `evals` = {name: (X, Y)}, each shared or
    per spec like the training data; every name gets a curve. `epochs` is the default of specs whose
    `epochs` is None. `callback(epoch, train_mse, eval_mse)` sees the whole population after every epoch
    and returns the networks to stop (e.g. pruning); `callback_epochs` (e.g. every 250th) limits the calls to
    those epochs, which lets the buckets run the epochs between alone (faster). A network whose train MSE
    stops being finite is stopped with stop_reason "diverged" (ANNRegressor raises instead; a population
    goes on).

    device "cpu" (numpy, or torch with backend="torch") or "cuda"; `threads`: BLAS / torch threads during
    training (None leaves the current setting; 1 was fastest on the 2-core development machine); `workers`:
    threads that train different buckets side by side (2 on 2 cores: ~1.3x faster here; the results are
    the same for any number, as each bucket is computed alone).

    The steps: check the inputs (`Population`), make the online lanes and the buckets, run them stretch by
    stretch between the callback's epochs (`_train`, on one `TrainState`), cut out each network's result."""
    xp = array_backend(device, backend)
    specs = _checked_specs(specs, epochs, device, workers)
    pop = _checked_population(specs, X_train, Y_train, evals, epochs)
    lane_groups = _lane_groups(pop)
    _check_epoch_memory(pop.epochs, lane_groups, len(specs), len(pop.names))
    online = _online_lanes(pop, lane_groups)
    with xp.threads(threads):
        buckets = _buckets(xp, pop, {i for _, ids in online for i in ids})
        state = TrainState.start(pop)
        jobs = [(bucket.cost, partial(_run_epochs, bucket)) for bucket in buckets]
        jobs += [(lanes.cost, partial(_run_lanes, lanes, ids)) for lanes, ids in online]
        order = [job for _, job in sorted(jobs, key=lambda job: -job[0])]
        _train(order, pop, state, callback, _due_epochs(callback, callback_epochs, pop.epochs), workers, buckets)
        return _results(pop, state, buckets, online)
