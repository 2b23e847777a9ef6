"""The job side of a sweep: one trial (`run_trial`), or a whole batch of trials trained as one population
(`run_batch`, for `hydra.sweeper.population=true`; docs/population_sweeps.md).

A population job gets the trials of one batch in `trial.batch` (JSON: each trial's Optuna id, number and the
`key: value` params the job applies to its own config). Every trial's config is the job config with its params
applied (`OmegaConf.update`, as Hydra applies a `key=value` override). ANN trials are then prepared as
`run_experiment` prepares them, with its own public steps (`plan_experiment`, `encode_splits`, `check_fit`, and
`assemble_result` for the metrics), the preprocessing is fitted once per (data, poses, preprocess) group, and the
networks of *all* trials train together in one `train_population` call (one per device and set of eval splits).
Each trial still reports its own curve to its own Optuna trial (one deferred `TrialReporter` each, their
writes batched into one transaction per reported epoch and one for all metrics; the pruner stops a trial's
networks through the population's stop mask), and writes into `<job dir>/trial_<number>/` exactly the
files a single run writes. Trials the population cannot train (the RBFN) run `run_experiment` one by one in the
same job. The job returns {trial number: {"state", "value", "reason", "job_dir"}} for the sweeper to tell.
A trial's `poses.*` choose its training poses as a single run's do (`select_poses`, so a group is also per
poses), and its every-frame metrics encode the clips once per group.

No Hydra here: the app passes the composed job config, its output folder and two callables.
"""

from __future__ import annotations

import copy
import json
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from omegaconf import DictConfig, OmegaConf
from sklearn.base import clone

from retarget_lab.data.poses import select_poses
from retarget_lab.errors import RetargetError
from retarget_lab.experiments.options import objective_split, objective_values
from retarget_lab.experiments.run import (
    EncodedSplits,
    ExperimentPlan,
    ExperimentResult,
    assemble_result,
    check_fit,
    encode_splits,
    plan_experiment,
    run_experiment,
)
from retarget_lab.io.run_files import write_json
from retarget_lab.models.population import NetSpec, PopulationResult, train_population
from retarget_lab.models.topology import huang_topology
from retarget_lab.pipeline.session import CaptureSession
from retarget_lab.sweep.ledger import FAULT_ATTR, environment_fault
from retarget_lab.sweep.trial import NullReporter, flush, interrupted_by, open_reporter

log = logging.getLogger("retarget_lab")

LoadData = Callable[[Mapping], CaptureSession]  # the data.* config -> the session
SaveRun = Callable[[ExperimentResult, dict, Path, CaptureSession], dict]  # writes a run's files; its trial attrs
STEPS_ATTR = "steps_total"  # trial user attr read by the sweeper's progress display
LEARNED = (
    "hidden_layers_",
    "coefs_",
    "intercepts_",
    "train_curve_",
    "eval_curves_",
    "eval_curve_",
    "n_epochs_trained_",
    "n_features_in_",
    "y_ndim_",
)


# ---------------------------------------------------------------------------------------------- one trial
def run_trial(config: dict, session: CaptureSession, out_dir: Path, save: SaveRun) -> float | list[float]:
    """One experiment as a sweep job runs it: reports to the job's trial, saves, raises TrialPruned when pruned.
    Returns the objective, or for an `objective` list its values (options.objective_values)."""
    with open_reporter(config.get("trial")) as reporter:
        pruned = []

        def report(step: int, value: float) -> bool:
            reporter.report(step, value)
            if reporter.should_prune():
                pruned.append(step)
            return bool(pruned)

        result = run_experiment(
            session,
            model=config["model"],
            preprocess=config["preprocess"],
            objective=objective_split(config["objective"]),
            region=config["region"],
            report=report,
            postprocess=config.get("postprocess"),
        )
        reporter.set_user_attrs(save(result, config, out_dir, session))
    if pruned:
        raise optuna.TrialPruned(f"pruned at step {pruned[0]}")
    return objective_values(result.metrics, config["objective"])


# ---------------------------------------------------------------------------------------------- a batch
@dataclass
class _Trial:
    number: int
    trial_id: int
    out_dir: Path
    config: dict = field(default_factory=dict)
    outcome: dict | None = None  # set once the trial is decided
    reporter: NullReporter = field(default_factory=NullReporter)
    session: CaptureSession | None = None
    plan: ExperimentPlan | None = None
    data: EncodedSplits | None = None  # the labelled splits and their encoding, shared by the trial's group
    nets: list[int] = field(default_factory=list)  # indices into the population, in fit_regions order
    pruned_at: int | None = None
    fit_seconds: float = 0.0

    def decide(self, state: str, value: float | None = None, reason: str | None = None) -> None:
        if self.outcome is None:
            self.outcome = {"state": state, "value": value, "reason": reason, "job_dir": str(self.out_dir)}

    def fail(self, err: BaseException) -> None:
        if interrupted_by(err):  # Ctrl-C, turned into another exception by the code it hit: stop the job
            raise KeyboardInterrupt from err
        self.decide("FAIL", reason=f"{type(err).__name__}: {' '.join(str(err).split()) or type(err).__name__}")
        fault = environment_fault(err)
        if fault and self.outcome is not None and self.outcome["state"] == "FAIL":  # the disk, not the config:
            self.outcome[FAULT_ATTR] = fault  # the sweeper runs the trial again on resume


@dataclass
class _Net:
    trial: _Trial
    region: str
    spec: NetSpec
    device: str
    data: dict[str, tuple[np.ndarray, np.ndarray]]  # split -> (inputs, targets), "train" first
    offset: int  # the step of this network's epoch 0 (regions report one after the other, as in a single run)


def trial_config(job_cfg: DictConfig, params: Mapping[str, Any], trial_id: int) -> dict:
    """The job config with one trial's params applied as Hydra applies `key=value`, resolved."""
    cfg = copy.deepcopy(job_cfg)
    for key, value in params.items():
        OmegaConf.update(cfg, key, value, merge=True)
    cfg.trial.id = trial_id
    cfg.trial.batch = None
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


def run_batch(job_cfg: DictConfig, out_dir: Path, load_data: LoadData, save: SaveRun) -> dict[int, dict]:
    """Run the trials of `job_cfg.trial.batch`; returns {number: {"state", "value", "reason", "job_dir"}}."""
    try:
        entries = json.loads(job_cfg.trial.batch)
        trials = [_Trial(int(e["number"]), int(e["id"]), out_dir / f"trial_{int(e['number'])}") for e in entries]
        params = [dict(e.get("params") or {}) for e in entries]
    except (TypeError, ValueError, KeyError) as err:
        raise RetargetError("trial.batch", f"needs a JSON list of {{id, number, params}}: {err}") from None
    workers = job_cfg.trial.get("workers")
    workers = 1 if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise RetargetError("trial.workers", f"must be an integer >= 1, got {workers!r}")
    base = copy.deepcopy(job_cfg)
    base.trial.batch = None  # not copied into every trial's config
    sessions: dict[str, CaptureSession | Exception] = {}
    studies: dict = {}  # (storage, study) -> the loaded study, shared by the trials' reporters
    single: list[_Trial] = []
    try:
        for trial, trial_params in zip(trials, params):
            try:
                trial.config = trial_config(base, trial_params, trial.trial_id)
                trial.session = _session(trial.config["data"], sessions, load_data)
                trial.session = select_poses(trial.session, **(trial.config.get("poses") or {}))  # as a single run
                if trial.config["model"].get("name") != "ann":
                    single.append(trial)  # what the population cannot train: run_experiment, in this job
                    continue
                trial.reporter = open_reporter(trial.config["trial"], deferred=True, studies=studies)
            except Exception as err:
                trial.fail(err)
        _train_ann_trials([t for t in trials if t.outcome is None and t not in single], workers)
        for trial in single:
            try:
                trial.decide("COMPLETE", run_trial(trial.config, trial.session, trial.out_dir, save))
            except optuna.TrialPruned:
                trial.decide("PRUNED")
            except Exception as err:
                trial.fail(err)
        for trial in trials:
            if trial.outcome is None:
                _finish(trial, save)
    finally:
        try:  # every trial's last step and metrics, in one transaction
            for trial in trials:
                trial.reporter.close()
            flush([trial.reporter for trial in trials])
        except Exception as err:  # the storage went away: the sweeper will say so when it tells
            log.warning("could not write the trials' last reports and metrics: %s", err)
    outcomes = {t.number: t.outcome for t in trials}
    write_json(out_dir / "batch.json", {str(n): o for n, o in outcomes.items()})
    for number, o in outcomes.items():
        log.info("trial #%d %s %s", number, o["state"], o["value"] if o["reason"] is None else o["reason"])
    return outcomes  # type: ignore[return-value]


def _session(data: Mapping, cache: dict, load_data: LoadData) -> CaptureSession:
    key = json.dumps(data, sort_keys=True)
    if key not in cache:
        try:
            session = load_data(data)
            session.validate()
            cache[key] = session
        except Exception as err:  # every trial on this data fails with the same reason
            if interrupted_by(err):
                raise KeyboardInterrupt from err
            cache[key] = err
    if isinstance(cache[key], Exception):
        raise cache[key]
    return cache[key]


# ---------------------------------------------------------------------------------------------- ANN trials
def _train_ann_trials(trials: list[_Trial], workers: int = 1) -> None:
    """Prepare every trial as run_experiment does, then train all their networks together (`workers`
    threads: train_population's)."""
    started = time.perf_counter()
    encodings: dict[str, tuple[ExperimentPlan, EncodedSplits]] = {}
    nets: list[_Net] = []
    for trial in trials:
        try:
            nets += _prepare(trial, encodings)
        except Exception as err:
            trial.fail(err)
    nets = [n for n in nets if n.trial.outcome is None]
    totals: dict[int, tuple[_Trial, int]] = {}  # the steps each trial will report: the sweep's progress display
    for net in nets:
        totals[id(net.trial)] = (net.trial, net.offset + net.spec.epochs)
    for trial, steps in totals.values():
        trial.reporter.set_user_attrs({STEPS_ATTR: steps})  # deferred: written with the first reported epoch
    # One population per device and set of eval splits (every network of a population has the same evals).
    populations: dict[tuple[str, tuple[str, ...]], list[int]] = {}
    for i, net in enumerate(nets):
        populations.setdefault((net.device, tuple(net.data)[1:]), []).append(i)
    results: dict[int, PopulationResult] = {}
    for (device, evals), members in populations.items():
        group = [nets[i] for i in members]
        callback, callback_epochs = _reporting_callback(group, evals)
        trained = train_population(
            [n.spec for n in group],
            [n.data["train"][0] for n in group],
            [n.data["train"][1] for n in group],
            evals={s: ([n.data[s][0] for n in group], [n.data[s][1] for n in group]) for s in evals},
            epochs=max(n.spec.epochs for n in group),
            callback=callback,
            callback_epochs=callback_epochs,
            device=device,
            workers=workers,
        )
        results |= dict(zip(members, trained))
    seconds = (time.perf_counter() - started) / max(len(trials), 1)
    for trial in trials:
        if trial.outcome is not None:
            continue
        trial.nets = [i for i, n in enumerate(nets) if n.trial is trial]
        trial.fit_seconds = seconds
        _install(trial, [(nets[i], results[i]) for i in trial.nets])


def _prepare(trial: _Trial, encodings: dict) -> list[_Net]:
    """run_experiment's plan, preprocessing and checks for one trial; its networks (not trained yet)."""
    config, session = trial.config, trial.session
    trial.plan = plan = plan_experiment(
        session, config["model"], config["preprocess"], config["objective"], config["region"], config.get("postprocess")
    )
    rt = plan.retargeter
    # The preprocessing is fitted once per (data, poses, preprocess) and shared: it does not depend on the model.
    key = json.dumps([config["data"], config.get("poses"), plan.preprocess], sort_keys=True, default=list)
    if key not in encodings:
        encodings[key] = plan, encode_splits(rt, session)
    first, trial.data = encodings[key]
    if first is not plan:  # the group's first trial fitted it
        fitted = first.retargeter
        rt.adopt_preprocessing(fitted.stabiliser_, fitted.transforms_, fitted.marker_mean_, fitted.marker_spread_)
    check_fit(plan, trial.data)

    nets, offset = [], 0
    for r in plan.fit_regions:
        est = rt.estimator(r)
        data = {s: (x[r], y[r]) for s, (x, y) in trial.data.encoded.items()}
        x, y = data["train"]
        hidden = huang_topology(y.shape[1], len(x)) if isinstance(est.hidden, str) else tuple(est.hidden)
        spec = NetSpec(
            tuple(int(h) for h in hidden),
            est.activation,
            est.optimizer,
            est.learning_rate,
            est.loss_reduction,
            est.init,
            est.seed,
            int(est.epochs),
            est.trainer,
        )
        nets.append(_Net(trial, r, spec, str(est.device), data, offset))
        offset += int(est.epochs)
    return nets


def _reporting_callback(nets: list[_Net], evals: tuple[str, ...]):
    """The population callback and the epochs it must be called at (those where some network's step is due).
    Each network whose step is due (every trial.report_every-th) reports its trial's objective split MSE
    (weight units) at step offset + epoch, as a single run does, all trials' values in one storage
    transaction; a trial its pruner stops has all its networks stopped."""
    offsets = np.array([n.offset for n in nets])
    every = np.array([int(n.trial.config["trial"].get("report_every") or 1) for n in nets])
    gain2 = np.array([n.trial.plan.retargeter.target_gain**2 for n in nets])
    objective = np.array([n.trial.config["objective"] for n in nets])
    reports = np.isin(objective, evals)  # objective=train: a single run reports nothing either
    due_epochs: set[int] = set()
    for net, k, on in zip(nets, every, reports):
        if on:  # the first epoch >= 1 with (offset + epoch) % k == 0, then every k-th
            due_epochs.update(range(-net.offset % k or k, net.spec.epochs + 1, k))

    def callback(epoch: int, train_mse: np.ndarray, eval_mse: dict[str, np.ndarray]) -> np.ndarray | None:
        steps = offsets + epoch
        due = reports & (steps % every == 0)
        if not due.any():
            return None
        values = np.full(len(nets), np.nan)
        for split in evals:
            values = np.where(objective == split, eval_mse[split], values)
        due &= np.isfinite(values)  # stopped or diverged
        touched: dict[int, _Trial] = {}
        for i in np.flatnonzero(due):
            trial = nets[i].trial
            trial.reporter.report(int(steps[i]), float(values[i] / gain2[i]))
            touched[id(trial)] = trial
        flush([t.reporter for t in touched.values()])  # this epoch's values of all trials: one transaction
        stop = np.zeros(len(nets), dtype=bool)
        for trial in touched.values():
            if trial.pruned_at is None and trial.reporter.should_prune():
                trial.pruned_at = int(max(steps[i] for i in np.flatnonzero(due) if nets[i].trial is trial))
            if trial.pruned_at is not None:
                stop |= np.array([n.trial is trial for n in nets])
        return stop

    return callback, sorted(due_epochs)


def _install(trial: _Trial, trained: list[tuple[_Net, PopulationResult]]) -> None:
    """Put the trained networks into the trial's Retargeter as fitted ANNRegressors; fail a diverged trial."""
    rt = trial.plan.retargeter
    models = {}
    for net, result in trained:
        if result.stop_reason == "diverged":  # ANNRegressor's error, at the epoch it would raise
            epoch = result.n_epochs_trained + 1
            problem = f"training diverged to NaN at epoch {epoch}; lower the learning rate"
            trial.fail(RetargetError("model.learning_rate", problem))
            return
        est, fitted = clone(rt.estimator(net.region)), result.to_estimator()
        for attr in LEARNED:
            setattr(est, attr, getattr(fitted, attr))
        models[net.region] = est
    rt.adopt_models(models, {net.region: net.data["train"][0] for net, _ in trained})  # + extrapolation calibration
    if trained:  # the last step a single run reports is the last region's last epoch (written on close)
        net, result = trained[-1]
        step, curve = net.offset + result.n_epochs_trained, result.eval_curves.get(trial.config["objective"])
        every = int(trial.config["trial"].get("report_every") or 1)
        if trial.pruned_at is None and curve is not None and len(curve) and step % every:
            trial.reporter.report(step, float(curve[-1]) / rt.target_gain**2)


def _finish(trial: _Trial, save: SaveRun) -> None:
    """The metrics, curves and predictions run_experiment returns for the trial (`assemble_result`), saved as a
    single run saves them. The trials of a group share `trial.data`, and with it the every-frame pass's encoded
    takes."""
    try:
        # fit_seconds: the trial's share of the batch's preprocessing + training
        result = assemble_result(trial.plan, trial.data, trial.session, trial.fit_seconds)
        trial.reporter.set_user_attrs(save(result, trial.config, trial.out_dir, trial.session))
    except Exception as err:
        trial.fail(err)
        return
    if trial.pruned_at is not None:
        trial.decide("PRUNED", reason=f"pruned at step {trial.pruned_at}")
    else:
        trial.decide("COMPLETE", result.objective)
