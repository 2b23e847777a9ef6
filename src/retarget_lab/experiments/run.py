"""One experiment as a plain function: fit on the training poses, evaluate on every labelled split.

`run_experiment(session, model={...}, preprocess={...})` is what the Hydra app calls, and what a notebook calls
directly. The dictionaries are the `model.*` and `preprocess.*` config groups, so a config file, a command-line
override and a notebook cell all speak the same names, and a key left out takes the same default in all three:
the packaged config's (conf/, read by `retarget_lab.defaults`; `options.model_options`, `options.preprocess_options`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree
from sklearn.base import clone

from retarget_lab.checks import check_ann_memory, check_epoch_memory, check_grid_memory
from retarget_lab.defaults import top_defaults
from retarget_lab.errors import RetargetError, few
from retarget_lab.evaluation.every_frame import every_frame_metrics, truth_inputs
from retarget_lab.evaluation.mse import mean_baseline, region_mse
from retarget_lab.evaluation.uncertainty import frame_errors
from retarget_lab.experiments.options import ANN_PARAMS, check_top, model_options, preprocess_options
from retarget_lab.io.run_files import TRIAL_WARNINGS_LOGGER
from retarget_lab.models import KERNELS, SHAPED_KERNELS, ANNRegressor, RBFNRegressor, select_shape, shape_grid
from retarget_lab.models.forward import fit_forward, region_forward, reprojection_mm, rig_forward
from retarget_lab.models.kernel_spec import KERNEL_MODELS, kernel_model, kernel_summary
from retarget_lab.models.linalg import RCOND_MIN
from retarget_lab.pipeline.blendfit import BlendfitRegressor
from retarget_lab.pipeline.params import postprocess_options
from retarget_lab.pipeline.plausibility import (
    DEFAULT_THRESHOLD,
    displaced_samples,
    far_samples,
    implausible_samples,
    sample_problems,
    zero_samples,
)
from retarget_lab.pipeline.postprocess import ACTIVE_THRESHOLD, Postprocess, active_weights
from retarget_lab.pipeline.retargeter import Retargeter
from retarget_lab.pipeline.session import SPLITS, CaptureSession, Layout

log = logging.getLogger(__name__)
warn_log = logging.getLogger(TRIAL_WARNINGS_LOGGER)  # a sweep keeps these in the job logs, off its console

TOP = top_defaults()  # the top-level options' defaults (conf/config.yaml): objective, region

SHAPELESS_KERNELS = tuple(k for k in KERNELS if k not in SHAPED_KERNELS)  # scipy's Rbf ignores epsilon for these
# blendfit solves in the stabilised markers' own mm: its regions' input transforms are the identity.
IDENTITY_PREPROCESS = {"standardise": False, "pca_variance": None, "pca_components": None, "whiten": False}
IDENTITY_PREPROCESS["scale"] = None


@dataclass
class ExperimentResult:
    metrics: dict
    curves: pd.DataFrame  # epoch, region, split, mse (weight units); empty for the RBFN
    predictions: pd.DataFrame  # split, take, frame, shape, region, label, prediction, baseline
    retargeter: Retargeter
    selection: pd.DataFrame = field(default_factory=pd.DataFrame)  # region, epsilon, mse (RBFN shape search)

    @property
    def objective(self) -> float:
        return self.metrics["objective"]


def run_experiment(
    session: CaptureSession,
    model: Mapping,
    preprocess: Mapping | None = None,
    objective: str = TOP["objective"],
    region: str | None = TOP["region"],
    report: Callable[[int, float], bool] | None = None,
    postprocess: Mapping | None = None,
) -> ExperimentResult:
    """Fit the pipeline on the "train" frames and measure MSE on train, val and test.

    `model` and `preprocess` are the `model.*` and `preprocess.*` options; the keys they leave out take the
    app's defaults (conf/model/<name>.yaml, conf/preprocess/paper.yaml), so `model={"name": "ann"}` is the
    experiment `retarget-lab model=ann` runs. `objective` names the split whose overall MSE is returned (a
    sweeper optimises it); `region` restricts the experiment to one region (the paper's ANN search trains each
    region on its own). `report(step, mse)` is called with the objective split's MSE during ANN training and may
    return True to stop (pruning). `postprocess` is the `postprocess.*` options (None: none), applied to every
    prediction before it is measured (retarget_lab.pipeline.postprocess; `postprocess_predicted`).

    The steps are public so that a population job (experiments.sweep_jobs) runs the same ones:
    `plan_experiment` (every check that needs no data), `encode_splits` (the preprocessing, fitted on the
    training frames), `check_fit` (the checks that need the encoded sizes), `fit_experiment` and
    `assemble_result` (metrics, curves and predictions).
    """
    plan = plan_experiment(session, model, preprocess, objective, region, postprocess)
    started = time.perf_counter()
    data = encode_splits(plan.retargeter, session)
    check_fit(plan, data)
    selection, shape = fit_experiment(plan, data, report)
    return assemble_result(plan, data, session, time.perf_counter() - started, selection, shape)


# ---------------------------------------------------------------------------- the steps
@dataclass
class ExperimentPlan:
    """An experiment with every option checked and completed from the defaults, before any data is touched: the
    model and preprocessing options it uses, the split it returns, the region it fits (None: all), and the
    pipeline it will fit (`retargeter`, unfitted)."""

    model: dict
    preprocess: dict
    objective: str
    region: str | None
    retargeter: Retargeter
    postprocess: dict = field(default_factory=lambda: {"name": "none"})  # the postprocess.* options
    rig: dict | None = None  # the session's rig forward model (data=rig: session.meta["forward"]), or None

    @property
    def fit_regions(self) -> list[str]:
        return [self.region] if self.region else list(self.retargeter.regions)


@dataclass
class EncodedSplits:
    """The labelled frames an experiment measures (`splits`: split -> Labelled) and their encoding by the
    fitted preprocessing (`encoded`: split -> (inputs, targets), each {region: array}). Experiments that share
    their data and preprocessing (a population job's trials) share one; `takes` caches the every-frame pass's
    encoded takes for all of them."""

    splits: dict[str, Labelled]
    encoded: dict[str, tuple[dict, dict]]
    takes: dict | None = None


def plan_experiment(
    session: CaptureSession,
    model: Mapping,
    preprocess: Mapping | None = None,
    objective: str = TOP["objective"],
    region: str | None = TOP["region"],
    postprocess: Mapping | None = None,
) -> ExperimentPlan:
    """Check every option (type, range, the objective split and region against the session) and build the
    unfitted pipeline; the options left out take their defaults (`model_options`, `preprocess_options`)."""
    session.validate()
    model = model_options(model)
    preprocess = preprocess_options(preprocess or {})
    postprocess = postprocess_options(postprocess)
    check_top({"objective": objective, "region": region})
    if objective not in SPLITS:
        raise RetargetError("objective", f"must be one of {', '.join(SPLITS)}, got {objective!r}")
    if not session.has_split(objective):
        raise RetargetError("objective", f"the session has no {objective!r} frames to measure")
    layout = session.layout
    if model["name"] == "blendfit":
        preprocess = preprocess | IDENTITY_PREPROCESS
    rig = session.meta.get("forward")
    if model["name"] == "blendfit" and model["source"] == "rig" and rig is None:
        raise RetargetError("model.source", "rig needs a session built from a rig (data=rig); this one has none")
    rt = Retargeter(layout, make_models(model, layout, regions=preprocess["regions"]), **preprocess)
    if region is not None and region not in rt.regions:
        raise RetargetError("region", f"unknown region {region!r} (regions: {', '.join(rt.regions)})")
    return ExperimentPlan(model, preprocess, objective, region, rt, postprocess, rig)


def encode_splits(rt: Retargeter, session: CaptureSession) -> EncodedSplits:
    """Fit `rt`'s preprocessing on the session's usable training frames, leave out the val and test frames it
    makes implausible, and encode every split (inputs and targets per region)."""
    splits = fit_on_usable(rt, session)
    return EncodedSplits(splits, {s: (rt.encode(f), rt.encode_weights(w)) for s, (f, w) in splits.items()})


def check_fit(plan: ExperimentPlan, data: EncodedSplits) -> None:
    """The checks that need the encoded data, before any training. For the ANN, in each fitted region: the
    network's parameters as `ANNRegressor.fit` checks them first, its memory estimate with the region's real
    input, output and sample counts, and finite inputs."""
    if plan.model["name"] != "ann":
        return
    rt, encoded = plan.retargeter, data.encoded
    n_samples = sum(len(x[plan.fit_regions[0]]) for x, _ in encoded.values())
    for r in plan.fit_regions:
        est = rt.estimator(r)
        est.check_params()
        x, y = encoded["train"][0][r], encoded["train"][1][r]
        if not isinstance(est.hidden, str):
            where = "model.hidden" if not isinstance(rt.models, Mapping) else f"model.region_hidden.{r}"
            check_ann_memory(tuple(est.hidden), x.shape[1], y.shape[1], n_samples, where)
        rows = len(x) if est.trainer == "online" else 0  # only the online trainer draws sample orders
        check_epoch_memory(int(est.epochs), rows, n_curves=len(encoded))
        for split, (inputs, targets) in encoded.items():
            if not (np.isfinite(inputs[r]).all() and np.isfinite(targets[r]).all()):
                raise RetargetError("data", f"region {r!r}: the {split!r} frames have missing markers (NaN inputs)")


def fit_experiment(
    plan: ExperimentPlan, data: EncodedSplits, report: Callable[[int, float], bool] | None = None
) -> tuple[pd.DataFrame, dict | None]:
    """Fit the models of the fitted regions, the RBFN's shape search first; returns the search's table (region,
    epsilon, split, mse; empty for the other models) and the shape chosen per region (None but for the RBFN)."""
    rt, fit_regions, encoded = plan.retargeter, plan.fit_regions, data.encoded
    selection, shape = pd.DataFrame(), None
    if plan.model["name"] == "rbfn":
        selection, shape = _select_shapes(rt, plan.model, encoded, fit_regions)
    inputs, targets = encoded["train"]
    evals = {s: e for s, e in encoded.items() if s != "train"}
    callback = _pruning_callback(report, rt, fit_regions, plan.objective) if report else None
    from_rig = plan.model["name"] == "blendfit" and plan.model["source"] == "rig"
    rt.fit_models(
        {r: inputs[r] for r in fit_regions},
        {r: targets[r] for r in fit_regions},
        {s: ({r: x[r] for r in fit_regions}, {r: y[r] for r in fit_regions}) for s, (x, y) in evals.items()},
        callback,
        {r: {"forward": f} for r, f in stabilised_rig(rt, plan.rig).items()} if from_rig else None,
    )
    return selection, shape


def stabilised_rig(rt: Retargeter, rig: Mapping | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """region -> (neutral, D) of the session's rig in `rt`'s stabilised coordinates ({} without a rig)."""
    if rig is None:
        return {}
    reference = None if rt.stabiliser_ is None else rt.stabiliser_.reference_
    neutral, deltas = rig_forward(rig["neutral"], rig["deltas"], rt.rigid_index_, reference)
    return {r: region_forward(neutral, deltas, rt.region_markers_[r], rt.region_shapes_[r]) for r in rt.regions}


def assemble_result(
    plan: ExperimentPlan,
    data: EncodedSplits,
    session: CaptureSession,
    fit_seconds: float,
    selection: pd.DataFrame | None = None,
    shape: dict | None = None,
) -> ExperimentResult:
    """The metrics, curves and predictions of a fitted plan (its retargeter's models fitted, or adopted from a
    population): metrics.json's content, whoever trained the models."""
    rt, fit_regions, splits = plan.retargeter, plan.fit_regions, data.splits
    selection = pd.DataFrame() if selection is None else selection
    name = plan.model["name"]
    metrics: dict = {"model": name, "objective_split": plan.objective}
    if shape is not None:
        metrics["shape"] = shape
    metrics["fit_seconds"] = fit_seconds
    post = Postprocess.from_options(plan.postprocess)
    predicted = postprocess_predicted(rt, post, session, splits, _predicted(rt, data.encoded, splits))
    metrics["postprocess"] = post.as_dict()
    metrics.update(_evaluate(rt, splits, predicted, fit_regions))
    metrics.update(exclusion_metrics(splits))
    metrics["pca_components"] = {r: int(data.encoded["train"][0][r].shape[1]) for r in fit_regions}  # PCA count
    metrics["objective"] = metrics["mse"][plan.objective][plan.region or "overall"]
    curves = _curves(rt, fit_regions)
    if name == "ann":
        metrics["ann"] = {r: _ann_summary(rt.models_[r], rt.target_gain**2) for r in fit_regions}
    add_frame_errors(metrics, rt, splits, predicted, fit_regions, session)
    add_warnings(metrics, selection, splits)
    if name in KERNEL_MODELS:
        metrics[name] = {r: kernel_summary(rt.models_[r], rt.target_gain**2) for r in fit_regions}
    if name == "blendfit":
        metrics["blendfit"] = {r: blendfit_summary(rt.models_[r]) for r in fit_regions}
    add_reprojection(metrics, rt, splits, predicted, fit_regions, plan.rig)
    predictions = _predictions(rt, splits, predicted, session, fit_regions)
    if data.takes is None:  # the every-frame pass's encoded takes: one encoding for all who share `data`
        data.takes = truth_inputs(rt, session)
    predictions = _beyond_paper(rt, session, splits, fit_regions, metrics, predictions, data.takes, post)
    add_face_metrics(metrics, rt, splits, predicted, fit_regions)
    return ExperimentResult(metrics, curves, predictions, rt, selection)


# ---------------------------------------------------------------------------- labelled frames
class Labelled(tuple):
    """One split's usable labelled frames: unpacks as (frames, weights); `.index` their positions among the
    split's label rows, `.names` their `take:frame`, `.left_out` the names of the labelled frames left out and
    `.why` the reason for each of them (name -> reason)."""

    def __new__(cls, frames: np.ndarray, weights: np.ndarray, index: np.ndarray, names: list, left_out: list, why=None):
        self = super().__new__(cls, (frames, weights))
        self.index, self.names, self.left_out = index, names, left_out
        self.why = dict(why or {})
        return self


def fit_on_usable(rt: Retargeter, session: CaptureSession) -> dict[str, Labelled]:
    """Fit `rt`'s preprocessing on the training frames that can be trusted and return every split's usable
    frames. Left out, each with its reason: frames with a missing marker; frames of any split with a marker at
    the origin or far from the others (`plausibility.sample_problems`); training frames whose rigid markers
    disagree or with a marker farther from its place in the other poses than any expression moves it
    (`plausibility.displaced_samples`, after a robust stabilisation); val and test frames the training frames
    make implausible (`drop_implausible`). So a bad training pose never widens the saved plausibility ranges."""
    splits = labelled_splits(session)
    names = session.layout.marker_names
    for split, part in splits.items():
        problems = sample_problems(part[0], names)
        splits[split] = _keep(split, part, np.array([p is None for p in problems]), problems)
    train = splits["train"]
    if rt.stabilise:
        rt.fit_preprocessing(train[0])
        fit = rt.rigid_fit(train[0])
        aligned = rt.align(train[0])
        far = displaced_samples(aligned)
        problems = [
            "its rigid markers disagree (unstable)"
            if bad
            else f"{names[int(np.argmax(f))]} displaced"
            if f.any()
            else None
            for bad, f in zip(fit.unstable, far)
        ]
        splits["train"] = _keep("train", train, np.array([p is None for p in problems]), problems)
    rt.fit_preprocessing(splits["train"][0])
    return drop_implausible(rt, splits)


def labelled_splits(session: CaptureSession) -> dict[str, Labelled]:
    """Every split's labelled frames with all markers visible: one rule for both models, every split, every
    metric and the mean baseline. A split left with no frame is an error that names it."""
    splits = {}
    for split in (s for s in SPLITS if session.has_split(s)):
        frames, weights, ok = session.complete_labelled(split)
        every = Labelled(frames, weights, np.arange(len(ok)), session.frame_names(split), [])
        splits[split] = _keep(split, every, ok, "missing markers")
    return splits


def drop_implausible(rt: Retargeter, splits: dict[str, Labelled], threshold: float = DEFAULT_THRESHOLD) -> dict:
    """The splits with the val and test frames that have a marker sample the training frames make implausible
    also left out (retarget_lab.pipeline.plausibility, as in a retargeted take); `rt` has its preprocessing fitted."""
    out = dict(splits)
    for split, part in splits.items():
        if split == "train":  # the training frames are what defines plausible
            continue
        frames = part[0]
        bad = zero_samples(frames) | far_samples(frames, rt.marker_mean_)
        if rt.stabilise:  # unstabilised coordinates carry each take's head pose: no distribution to compare to
            aligned = rt.align(np.where(bad[..., None], np.nan, frames))
            bad |= implausible_samples(aligned, rt.marker_mean_, rt.marker_spread_, threshold)
        unstable = rt.unstable_frames(frames)
        names = rt.layout.marker_names
        why = [
            "its rigid markers disagree (unstable)"
            if u
            else f"{names[int(np.argmax(b))]} implausible"
            if b.any()
            else None
            for u, b in zip(unstable, bad)
        ]
        out[split] = _keep(split, part, ~(bad.any(axis=1) | unstable), why)
    return out


def _why(unstable: bool, bad: np.ndarray, names, what: str) -> str | None:
    """Why a frame is left out: its rigid fit, else its first bad marker; None when it is kept."""
    if unstable:
        return "its rigid markers disagree (unstable)"
    return f"{names[int(np.argmax(bad))]} {what}" if bad.any() else None


def _keep(split: str, part: Labelled, ok: np.ndarray, why: str | list) -> Labelled:
    """`part` without the frames not `ok`; `why` says why (one reason for all, or one per frame)."""
    gone = [n for n, good in zip(part.names, ok) if not good]
    reasons = [why] * len(part.names) if isinstance(why, str) else why
    new_why = {**part.why, **{n: r for n, r, good in zip(part.names, reasons, ok) if not good}}
    left_out = part.left_out + gone
    if not ok.any():
        reasons = {new_why.get(n, "missing markers") for n in left_out}
        what = (
            f"have {reasons.pop()} ({few(left_out)})"
            if len(reasons) == 1 and isinstance(why, str)
            else "are unusable: " + few([f"{n} ({new_why.get(n, 'missing markers')})" for n in left_out])
        )
        raise RetargetError("data", f"no {split!r} frame left: all {len(left_out)} labelled {split} frames {what}")
    if ok.all():
        return part
    names = [n for n, good in zip(part.names, ok) if good]
    return Labelled(part[0][ok], part[1][ok], part.index[ok], names, left_out, new_why)


def exclusion_metrics(splits: dict[str, Labelled]) -> dict:
    """n_labelled (frames labelled per split), unstable_frames (the names of those left out) and
    excluded_frames (split -> name -> why it was left out)."""
    return {
        "n_labelled": {s: len(p[0]) + len(p.left_out) for s, p in splits.items()},
        "unstable_frames": {s: list(p.left_out) for s, p in splits.items()},
        "excluded_frames": {s: {n: p.why.get(n, "missing markers") for n in p.left_out} for s, p in splits.items()},
    }


# ---------------------------------------------------------------------------- models
def make_models(spec: Mapping, layout: Layout, regions: bool = True):
    """Estimators from a `model.*` config (completed from its defaults, `model_options`): one for every region,
    or a mapping region -> estimator."""
    spec = model_options(spec)
    name = spec["name"]
    if name in KERNEL_MODELS:
        return kernel_model(spec)
    if name == "blendfit":
        params = {k: spec[k] for k in BlendfitRegressor._get_param_names() if k in spec and k != "shape_names"}
        region_layout = layout if regions else layout.whole_face()
        return {
            r: BlendfitRegressor(**params, shape_names=tuple(region_layout.shapes_in(r))) for r in region_layout.regions
        }
    if name == "rbfn":
        return RBFNRegressor(kernel=spec["kernel"], epsilon=spec["epsilon"], smooth=spec["smooth"])
    params = {k: spec[k] for k in ANN_PARAMS}
    if spec["hidden"] is not None:
        return ANNRegressor(hidden=_topology(spec["hidden"]), **params)
    # One topology per region, as in the paper's final system; regions it does not name get Huang's.
    per_region = dict(spec["region_hidden"] or {})
    unknown = sorted(set(per_region) - set(layout.regions) - {"face"})
    if unknown:
        raise RetargetError(
            "model.region_hidden", f"unknown region {unknown[0]!r} (regions: {', '.join(layout.regions)})"
        )
    region_names = layout.regions if regions else ["face"]
    return {r: ANNRegressor(hidden=_topology(per_region.get(r, "huang")), **params) for r in region_names}


def _topology(hidden):
    return hidden if isinstance(hidden, str) else tuple(int(h) for h in hidden)


# ---------------------------------------------------------------------------- RBF shape search
def _select_shapes(rt: Retargeter, spec: Mapping, encoded: dict, fit_regions: list[str]):
    """The paper's shape-parameter grid (section 5.2), selected on validation frames by default.

    Selecting on the test frames (as the paper did) is available as `model.select_on=test`; the metrics then
    say `optimistic: true`, because the test error is no longer an unbiased estimate.
    """
    kernel, select_on = spec["kernel"], spec["select_on"]
    search = spec["shape_search"] and spec["epsilon"] is None and kernel not in SHAPELESS_KERNELS
    chosen, rows = {}, []
    if search and select_on not in encoded:
        raise RetargetError(
            "model.select_on",
            f"the session has no {select_on!r} frames; label some frames '{select_on}' or set model.shape_search=false",
        )
    models = {r: clone(rt.estimator(r)) for r in rt.regions}
    for region in fit_regions:
        if not search:
            chosen[region] = {"epsilon": spec["epsilon"], "selected_on": None, "optimistic": False}
            continue
        x, y = encoded["train"][0][region], encoded["train"][1][region]
        grid = shape_grid(x, width=spec["shape_width"], step=spec["shape_step"])
        if len(grid) == 0:
            raise RetargetError("model.shape_width", f"region {region!r}: the shape grid has no positive value")
        n_eval = max(len(encoded[s][0][region]) for s in encoded if s != "train")
        check_grid_memory(len(grid), len(x), n_eval, y.shape[1])
        # The MSE curve over the grid on every labelled split (the paper's figure plots the test curve);
        # the choice itself looks at `select_on` only.
        for split in (s for s in encoded if s != "train"):
            xs, ys = encoded[split][0][region], encoded[split][1][region]
            eps, mse = select_shape(x, y, xs, ys, kernel, grid, smooth=spec["smooth"])
            rows.append(
                pd.DataFrame(
                    {"region": region, "epsilon": grid, "split": split, "mse": np.asarray(mse) / rt.target_gain**2}
                )
            )
            if split == select_on:
                best = eps
        models[region].set_params(epsilon=float(best))
        chosen[region] = {"epsilon": float(best), "selected_on": select_on, "optimistic": select_on == "test"}
    rt.models = models
    return (pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()), chosen


# ---------------------------------------------------------------------------- ANN curves and pruning
def _pruning_callback(report, rt: Retargeter, fit_regions: list[str], objective: str):
    """Report the objective split's MSE (weight units) to the sweeper. Regions train one after the other, so
    the step is the epoch counted across regions (region k starts after the epochs of regions 0..k-1)."""
    epochs = [getattr(rt.estimator(r), "epochs", 0) for r in fit_regions]
    offsets = dict(zip(fit_regions, np.cumsum([0] + epochs)))

    def callback(region, epoch, train_mse, eval_mse):
        value = eval_mse.get(objective) if isinstance(eval_mse, Mapping) else eval_mse
        if value is None:
            return False
        return bool(report(int(offsets[region]) + epoch, float(value) / rt.target_gain**2))

    return callback


def _curves(rt: Retargeter, fit_regions: list[str]) -> pd.DataFrame:
    """One row per (region, split, epoch): the MSE in weight units, epochs counted from 1."""
    g2 = rt.target_gain**2
    parts = []  # (region, split, curve)
    for region in fit_regions:
        m = rt.models_[region]
        curves = {"train": getattr(m, "train_curve_", None), **(getattr(m, "eval_curves_", None) or {})}
        parts += [(region, split, np.asarray(c, dtype=float)) for split, c in curves.items() if c is not None]
    if not parts:
        return pd.DataFrame(columns=["epoch", "region", "split", "mse"])
    lengths = [len(c) for _, _, c in parts]
    return pd.DataFrame(
        {
            "epoch": np.concatenate([np.arange(1, n + 1) for n in lengths]),
            "region": np.repeat(np.array([r for r, _, _ in parts], dtype=object), lengths),
            "split": np.repeat(np.array([s for _, s, _ in parts], dtype=object), lengths),
            "mse": np.concatenate([c for _, _, c in parts]) / g2,
        }
    )


def _ann_summary(model, gain2: float) -> dict:
    """The network's layers and epochs, and each curve's best epoch (the first minimum) and MSE (weight units)."""
    out = {
        "hidden_layers": [int(h) for h in model.hidden_layers_],
        "epochs_trained": int(model.n_epochs_trained_),
    }
    curves = {"train": getattr(model, "train_curve_", None), **(getattr(model, "eval_curves_", None) or {})}
    for split in sorted(k for k, c in curves.items() if c is not None):
        curve = np.asarray(curves[split], dtype=float)
        if not np.isfinite(curve).any():
            continue
        best = int(np.nanargmin(curve))
        out[f"best_{split}_epoch"] = best + 1
        out[f"best_{split}_mse"] = float(curve[best] / gain2)
    return out


# ---------------------------------------------------------------------------- evaluation
def _predicted(rt: Retargeter, encoded: dict, splits: dict) -> dict[str, np.ndarray]:
    """Each split's predicted weights, from its already encoded inputs (= rt.predict(frames), without encoding
    the frames again)."""
    return {s: rt.decode_weights(rt.predict_encoded(encoded[s][0]), len(frames)) for s, (frames, _) in splits.items()}


def _evaluate(rt: Retargeter, splits: dict, predicted: dict, fit_regions: list[str]) -> dict:
    train_weights = splits["train"][1]
    layout = rt.layout
    mse, base, counts = {}, {}, {}
    for split, (frames, weights) in splits.items():
        mse[split] = _restrict(region_mse(predicted[split], weights, layout), fit_regions, rt)
        base[split] = _restrict(
            region_mse(mean_baseline(train_weights, len(weights)), weights, layout), fit_regions, rt
        )
        counts[split] = len(frames)
    return {"mse": mse, "baseline_mse": base, "n_frames": counts, "regions": fit_regions}


def _restrict(table: dict, fit_regions: list[str], rt: Retargeter) -> dict:
    if fit_regions == rt.regions:
        return table
    return {r: table[r] for r in fit_regions} | {"overall": table[fit_regions[0]]}


def _predictions(
    rt: Retargeter, splits: dict, predicted: dict, session: CaptureSession, fit_regions: list[str]
) -> pd.DataFrame:
    """One row per (split, shape of a fitted region, labelled frame): label, prediction and the train-mean
    baseline; rows grouped by split, then shape, then frame."""
    train_mean = splits["train"][1].mean(axis=0)
    names = np.asarray(rt.layout.shape_names, dtype=object)
    regions = np.array([rt.layout.shape_regions[n] for n in names], dtype=object)
    cols = np.flatnonzero(np.isin(regions, fit_regions))
    keys = ("split", "take", "frame", "shape", "region", "label", "prediction", "baseline")
    columns: dict[str, list] = {k: [] for k in keys}
    for split, (_, weights) in splits.items():
        take, frame = _label_keys(session, split, splits[split])
        n = len(weights)
        columns["split"].append(np.full(n * len(cols), split, dtype=object))
        columns["take"].append(np.tile(take, len(cols)))
        columns["frame"].append(np.tile(frame, len(cols)))
        columns["shape"].append(np.repeat(names[cols], n))
        columns["region"].append(np.repeat(regions[cols], n))
        columns["label"].append(weights[:, cols].T.ravel())
        columns["prediction"].append(predicted[split][:, cols].T.ravel())
        columns["baseline"].append(np.repeat(train_mean[cols], n))
    return pd.DataFrame({k: np.concatenate(v) for k, v in columns.items()})


def _label_keys(session: CaptureSession, split: str, part: Labelled) -> tuple[np.ndarray, np.ndarray]:
    """The take and frame of each of `part`'s frames (its rows of session.labels). Kept on `part`: the trials of
    a population job share their splits, and selecting the rows again for each of 344 trials took ~1 s."""
    cached = getattr(part, "_label_keys", None)
    if cached is not None and cached[0] is session.labels:
        return cached[1], cached[2]
    labels = session.labels[session.labels["split"] == split].iloc[part.index]
    take, frame = labels["take"].to_numpy(dtype=object), labels["frame"].to_numpy()
    part._label_keys = (session.labels, take, frame)
    return take, frame


# ---------------------------------------------------------------------------- per-frame errors and warnings
def add_frame_errors(
    metrics: dict,
    rt: Retargeter,
    splits: dict,
    predicted: dict,
    fit_regions: list[str],
    session: CaptureSession | None = None,
) -> None:
    """metrics["frame_errors"][split][region]: the squared error of each usable labelled val / test frame,
    averaged over the region's shapes (`uncertainty.frame_errors`; their mean is metrics["mse"]), so a report
    can put a bootstrap interval over the frames on each MSE. NaN (a frame with no prediction) is None.
    With the session, metrics["frame_keys"][split] = {"take": [...], "frame": [...]}: each of those frames'
    take and frame number, in the same order, so the interval resamples neighbouring frames together
    (`uncertainty.bootstrap_interval`). A separate key: readers of frame_errors see the same table as before."""
    out, keys = {}, {}
    for split in (s for s in ("val", "test") if s in splits):
        errors = frame_errors(predicted[split], splits[split][1], rt.layout)
        errors = {r: errors[r] for r in fit_regions} | {
            "overall": errors["overall" if fit_regions == rt.regions else fit_regions[0]]
        }
        out[split] = {r: [float(v) if np.isfinite(v) else None for v in e] for r, e in errors.items()}
        if session is not None:
            take, frame = _label_keys(session, split, splits[split])
            keys[split] = {"take": [str(t) for t in take], "frame": [int(f) for f in frame]}
    metrics["frame_errors"] = out
    if keys:
        metrics["frame_keys"] = keys


def add_warnings(metrics: dict, selection: pd.DataFrame, splits: Mapping[str, Labelled] | None = None) -> None:
    """Choices a reader should not trust without a look, logged and listed in metrics["warnings"]: a shape
    parameter at the edge of its grid (the best value may lie outside it), and an ANN whose objective curve is
    lowest at its last epoch (it was still improving: more epochs may help), and grid values whose RBF system was
    too ill-conditioned to use (`models.linalg.RCOND_MIN`). The first two are also marked beside the
    choice: metrics["shape"][region]["at_grid_edge"], metrics["ann"][region]["min_at_last_epoch"]."""
    warnings = []
    for region, chosen in (metrics.get("shape") or {}).items():
        edge = grid_edge(chosen.get("epsilon"), selection, region)
        chosen["at_grid_edge"] = edge
        if edge:
            grid = selection[selection["region"] == region]["epsilon"]
            lo, hi = float(grid.min()), float(grid.max())
            warnings.append(
                f"region {region}: shape parameter {chosen['epsilon']:.4g} chosen on the {edge} edge of its grid "
                f"[{lo:.4g}, {hi:.4g}]; the best value may lie outside it"
            )
        warnings += unusable_shapes(selection, region)
    split = metrics.get("objective_split", TOP["objective"])
    for region, summary in (metrics.get("ann") or {}).items():
        best, trained = summary.get(f"best_{split}_epoch"), summary.get("epochs_trained")
        summary["min_at_last_epoch"] = bool(best is not None and best == trained)
        if summary["min_at_last_epoch"]:
            warnings.append(
                f"region {region}: the {split} MSE is lowest at the last epoch ({trained}); the network "
                "was still improving, more epochs may help"
            )
    if splits is not None:
        copies = copied_frames(splits)
        metrics["copied_frames"] = copies
        warnings += [copies_warning(split, pairs) for split, pairs in copies.items() if pairs]
    for text in warnings:
        warn_log.warning("%s", text)
    metrics["warnings"] = warnings


COPY_TOLERANCE = 1e-6  # x the training frames' extent: two captured frames never agree so closely on every marker


def copied_frames(splits: Mapping[str, Labelled]) -> dict[str, dict[str, str]]:
    """split -> {val or test frame: the training frame it copies}: the frames whose every marker coordinate lies
    within COPY_TOLERANCE x the training frames' extent (the largest coordinate range) of a training frame's.
    An interpolating model scores such a frame perfectly (val MSE 0.00000), so its split measures nothing."""
    train = splits.get("train")
    if train is None or not len(train[0]):
        return {}
    points = train[0].reshape(len(train[0]), -1)
    whole = np.flatnonzero(np.isfinite(points).all(axis=1))  # usable frames are complete; a NaN would break the tree
    if not len(whole):
        return {}
    extent = float(np.ptp(train[0][whole].reshape(-1, 3), axis=0).max())
    tolerance = COPY_TOLERANCE * max(extent, np.finfo(float).tiny)
    tree = cKDTree(points[whole])
    out = {}
    for split, part in splits.items():
        if split == "train" or not len(part[0]):
            continue
        query = part[0].reshape(len(part[0]), -1)
        rows = np.flatnonzero(np.isfinite(query).all(axis=1))  # a frame with a missing marker copies nothing
        distance, nearest = tree.query(query[rows], p=np.inf, distance_upper_bound=tolerance)
        out[split] = {
            part.names[i]: train.names[whole[j]] for i, j, d in zip(rows, nearest, distance) if np.isfinite(d)
        }
    return out


def copies_warning(split: str, pairs: dict[str, str]) -> str:
    shown = few([f"{frame} = train {source}" for frame, source in pairs.items()])
    return (
        f"{len(pairs)} {split} frame{'s' if len(pairs) > 1 else ''} {'are copies' if len(pairs) > 1 else 'is a copy'} "
        f"of training frames (every marker within {COPY_TOLERANCE:g} x the frames' extent): {shown}; "
        f"the {split} MSE does not measure generalisation on them"
    )


def unusable_shapes(selection: pd.DataFrame, region: str) -> list[str]:
    """The warning for a region's grid values that the search scored unusable (inf: an ill-conditioned or
    singular RBF system), once per region, with how many and the range they span."""
    if not len(selection) or "mse" not in selection:
        return []
    rows = selection[(selection["region"] == region)].drop_duplicates("epsilon")
    bad = rows[~np.isfinite(rows["mse"].to_numpy(dtype=float))]["epsilon"]
    if not len(bad):
        return []
    return [
        f"region {region}: {len(bad)} of {len(rows)} shape values in [{bad.min():.4g}, {bad.max():.4g}] give an "
        f"ill-conditioned RBF system (reciprocal condition number < {RCOND_MIN:g}) and were not used"
    ]


def grid_edge(epsilon: float | None, selection: pd.DataFrame, region: str) -> str | None:
    """'lower' or 'upper' when `epsilon` is the smallest or largest value of the region's searched grid."""
    if epsilon is None or not len(selection):
        return None
    grid = selection[selection["region"] == region]["epsilon"].to_numpy(dtype=float)
    if len(grid) < 2:
        return None
    if np.isclose(epsilon, grid.min()):
        return "lower"
    return "upper" if np.isclose(epsilon, grid.max()) else None


# ---------------------------------------------------------------------------- errors on the face
def blendfit_summary(model: BlendfitRegressor) -> dict:
    """What a region's blendfit chose: its forward model's source, ridge alpha and leave-one-out error (mm^2)."""
    loo = [v for v in model.loo_mse_ if np.isfinite(v)]
    return {
        "source": model.source,
        "alpha": model.alpha_,
        "loo_mse_mm2": min(loo) if loo else None,
        "symmetry_pairs": int(len(model.symmetry_pairs_)),
        "exclusive_pairs": int(len(model.exclusive_pairs_)),
    }


def add_reprojection(
    metrics: dict, rt: Retargeter, splits: dict, predicted: dict, fit_regions: list[str], rig: Mapping | None
) -> None:
    """metrics["reprojection_mm"][split][region | overall]: the mean distance in mm between each labelled frame's
    stabilised markers and where a forward model puts them for the predicted weights. The forward model: the
    session's rig (data=rig), else blendfit's own, else one fitted on the training poses (ridge, leave-one-out
    alpha; `models.forward`). Needs the stabilised markers in the session's units: absent unstabilised."""
    if rt.stabiliser_ is None:
        return
    forward = stabilised_rig(rt, rig)
    own = isinstance(rt.models_.get(fit_regions[0]), BlendfitRegressor)
    source = "rig" if forward else "blendfit" if own else "fit"
    train_frames, train_weights = splits["train"]
    train = rt.align(train_frames)
    out: dict = {}
    for region in fit_regions:
        idx, cols = rt.region_markers_[region], rt.region_shapes_[region]
        if region not in forward:
            model = rt.models_[region]
            if source == "blendfit":
                forward[region] = (model.neutral_, model.D_)
            else:
                x = train[:, idx].reshape(len(train), -1)
                forward[region] = fit_forward(x, train_weights[:, cols], (1e-3, 1e-2, 1e-1, 1.0, 10.0))[:2]
        neutral, D = forward[region]
        for split, (frames, _) in splits.items():
            x = rt.align(frames)[:, idx].reshape(len(frames), -1)
            err = reprojection_mm(D, predicted[split][:, cols], x, neutral)
            out.setdefault(split, {})[region] = float(np.nanmean(err)) if np.isfinite(err).any() else None
    for table in out.values():  # overall: over the regions' markers, each marker counted once
        sizes = {r: len(rt.region_markers_[r]) for r in table}
        known = {r: v for r, v in table.items() if v is not None}
        table["overall"] = sum(v * sizes[r] for r, v in known.items()) / sum(sizes[r] for r in known) if known else None
    metrics["reprojection_mm"] = out
    metrics["reprojection_forward"] = source


def _beyond_paper(rt, session, splits, fit_regions, metrics, predictions, inputs=None, post=None) -> pd.DataFrame:
    """docs/beyond_paper.md: every-frame MSE and smoothness where the session has per-frame truth (metrics
    key "every_frame"; `inputs`: the takes' encoded frames, if the caller has them), and a model's predictive
    std beside each prediction (column "std", model=gp)."""
    if "pose_selection" in session.meta:
        metrics["poses"] = session.meta["pose_selection"]
    every = every_frame_metrics(rt, session, fit_regions, splits["train"][1], inputs, post)
    if every is not None:
        metrics["every_frame"] = every
    if not rt.has_std:
        return predictions
    cols = np.flatnonzero(np.isin([rt.layout.shape_regions[n] for n in rt.layout.shape_names], fit_regions))
    std = [rt.predict_std(frames)[:, cols].T.ravel() for frames, _ in splits.values()]  # _predictions' order
    return predictions.assign(std=np.concatenate(std))


# ---------------------------------------------------------------------------- postprocess, sparsity, roughness
def postprocess_predicted(
    rt: Retargeter, post: Postprocess, session: CaptureSession, splits: dict, predicted: dict
) -> dict[str, np.ndarray]:
    """Each split's predictions postprocessed (pipeline.postprocess). clip acts on each frame alone; a temporal
    filter needs the frames around a labelled frame, so the model predicts every frame of the take it comes
    from, the filter runs over that take (per region, per run of frames with every marker), and the labelled
    frame gets its filtered value: what retargeting the take would write for it."""
    if post.name == "none":
        return predicted
    if not post.temporal:
        return {s: post.apply(p, session.rate) for s, p in predicted.items()}
    groups = [rt.region_shapes_[r] for r in rt.regions]
    filtered: dict[str, np.ndarray] = {}  # take -> its postprocessed predictions, shared by the splits
    out = {}
    for split, part in splits.items():
        takes, frames = _label_keys(session, split, part)
        rows = predicted[split].copy()
        for take in dict.fromkeys(takes):
            if take not in filtered:
                filtered[take] = post.apply(rt.predict(session.takes[take]), session.rate, groups)
            at = takes == take
            rows[at] = filtered[take][frames[at].astype(int)]
        out[split] = rows
    return out


def add_face_metrics(metrics: dict, rt: Retargeter, splits: dict, predicted: dict, fit_regions: list[str]) -> None:
    """metrics["active_weights"]: per split, the mean number of the fitted shapes' weights per labelled frame
    above ACTIVE_THRESHOLD, predicted and labelled (sparsity, beside the MSE); metrics["roughness"]: the
    every-frame pass's mean absolute second difference of the predicted curves and the truth's (None where
    the session has no per-frame truth: labelled frames are not consecutive)."""
    cols = np.concatenate([rt.region_shapes_[r] for r in fit_regions])
    table: dict = {"threshold": ACTIVE_THRESHOLD}
    for split, (_, weights) in splits.items():
        table[split] = {"pred": active_weights(predicted[split][:, cols]), "label": active_weights(weights[:, cols])}
    every = metrics.get("every_frame") or {}
    if "active_weights" in every:
        table["every_frame"] = every["active_weights"]
    metrics["active_weights"] = table
    smooth = every.get("smoothness") or {}
    metrics["roughness"] = {k: smooth.get(k) for k in ("pred", "truth", "ratio")} if smooth else None
