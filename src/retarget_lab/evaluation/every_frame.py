"""Every-frame evaluation: where a session knows the true weights of every frame (the embedded clips, the rig
take, a session folder's optional truth/ files), a run is also measured on every frame of the performance,
not only on its 9 labelled test frames.

Which frames count (`performance_truth`): every frame of a take with per-frame truth, except
- a take's frames whose block split is "train" when the session gives a per-frame split (`meta["splits"]`, the
  rig session's blocks; a truth file's `split` column), so frames the model was fitted near are left out;
- without a per-frame split, a take that holds training labels (the embedded session's FACS pose take: the
  poses, not a performance).

What is reported (`every_frame_metrics`, metrics.json key "every_frame"), in weight units, on the model's
output after the run's `postprocess.*` (retarget_lab.pipeline.postprocess; none by default: the raw output),
filtered over each whole take, without gap filling: the same predictions as the labelled-frame MSE:
- mse: per region and overall, over the counted frames whose region's markers are all visible, and the same
  for the training-mean baseline;
- smoothness: the mean absolute second difference |w[t+1] - 2 w[t] + w[t-1]| of the predicted curves over
  every shape and every three consecutive counted frames with a prediction, beside the truth's on the same
  frames, and their ratio (1: as smooth as the truth; 5: five times the frame-to-frame jitter);
- for a model with a predictive std (model=gp): its mean, and the fraction of weights within 2 std of the
  truth (0.95 for a calibrated Gaussian).
- active_weights: the mean number of weights per counted frame with a prediction above
  pipeline.postprocess.ACTIVE_THRESHOLD, predicted and true (sparsity);
- flags: per fitted region, over the counted frames with a prediction, the fraction flagged
  `extrapolated_<region>` (None where the model has no extrapolation calibration) and `pinned_<region>`
  (retarget_lab.pipeline.extrapolation, on the raw output, as a retargeted take flags it), and the region's
  MSE over the frames with either flag and over the others (None where there is none).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from retarget_lab.errors import RetargetError
from retarget_lab.evaluation.mse import region_mse
from retarget_lab.pipeline import extrapolation
from retarget_lab.pipeline.postprocess import Postprocess, active_weights
from retarget_lab.pipeline.retargeter import Retargeter
from retarget_lab.pipeline.session import CaptureSession


def performance_truth(session: CaptureSession) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """take -> (truth (T, B) in shape_names order, (T,) bool mask of the frames that count); {} without truth."""
    truth = session.meta.get("truth") or {}
    splits = session.meta.get("splits") or {}
    train_takes = set(session.labels.loc[session.labels["split"] == "train", "take"])
    out = {}
    for take, weights in truth.items():
        if take not in session.takes:
            raise RetargetError(f"session {session.name!r} truth", f"take {take!r} is not in the session")
        weights = np.asarray(weights, dtype=float)
        shape = (len(session.takes[take]), len(session.shape_names))
        if weights.shape != shape:
            raise RetargetError(f"session {session.name!r} truth", f"take {take!r}: {weights.shape}, expected {shape}")
        if take in splits:
            mask = np.asarray(splits[take]) != "train"
        elif take in train_takes:
            continue
        else:
            mask = np.ones(len(weights), dtype=bool)
        if mask.any():
            out[take] = (weights, mask)
    return out


class TruthInputs(dict):
    """take -> `rt.encode(its frames)` for the takes every_frame_metrics measures, with what the trials of one
    preprocessing group share besides: the session's `performance_truth` (`parts`) and, per set of fitted
    shapes, the truth's columns, second differences and baseline MSE (`truths`, filled as trials ask)."""

    def __init__(self, encoded: dict[str, dict[str, np.ndarray]], parts: dict) -> None:
        super().__init__(encoded)
        self.parts = parts
        self.truths: dict[tuple, _Truth] = {}


@dataclass
class _Truth:
    """The truth as every_frame_metrics reads it for one set of fitted shapes `cols`."""

    takes: dict[str, tuple[np.ndarray, np.ndarray]]  # take -> (truth[:, cols], its second differences, all frames)
    rows: np.ndarray  # the counted frames: every shape when every region is fitted, else the fitted ones (C order)
    baselines: dict[bytes, dict[str, float]] = field(default_factory=dict)  # train mean -> baseline MSE table


def truth_inputs(rt: Retargeter, session: CaptureSession) -> TruthInputs:
    """take -> rt.encode(its frames), for the takes every_frame_metrics measures. Encoding (stabilising and
    reducing every frame) is most of the pass's cost and depends on the preprocessing only, so a caller that
    measures many models fitted on one preprocessing (a population job's trials) encodes once and passes it."""
    parts = performance_truth(session)
    return TruthInputs({take: rt.encode(session.takes[take]) for take in parts}, parts)


def every_frame_metrics(
    rt: Retargeter,
    session: CaptureSession,
    fit_regions: list[str],
    train_weights: np.ndarray,
    inputs: dict[str, dict[str, np.ndarray]] | None = None,
    post: Postprocess | None = None,
) -> dict | None:
    """The "every_frame" entry of metrics.json (see the module docstring), or None without per-frame truth.
    `inputs`: the takes' encoded frames (`truth_inputs`) when the caller already has them; `post`: the run's
    postprocess (None: none).

    Only the fitted regions' shapes are predicted and measured: the values are those of the whole-matrix
    definition (`rt.predict(frames)` on every shape, then its fitted columns), bit for bit. Every array that
    definition reduced (a mean) is built here by the same numpy operations on arrays of the same layout
    (a fitted-columns matrix `x[:, sel]` of a C-ordered matrix, as `pred[:, cols]` was), because the order
    of a mean's additions follows the array's memory layout."""
    shared = inputs if isinstance(inputs, TruthInputs) else None
    parts = shared.parts if shared is not None else performance_truth(session)
    if not parts:
        return None
    cols = np.concatenate([rt.region_shapes_[r] for r in fit_regions])
    sel = np.arange(len(cols))  # the fitted columns of a matrix that holds only those
    every_shape = fit_regions == rt.regions
    known = _truth(parts, cols, every_shape, shared)
    preds, d2_pred, d2_truth, stds, flag_rows = [], [], [], [], []
    for take, (truth, mask) in parts.items():
        encoded = rt.encode(session.takes[take]) if inputs is None else inputs[take]
        raw = _decoded(rt, encoded, fit_regions)  # (T, len(cols)), C-ordered: = rt.predict(frames)[:, cols]
        fitted = _postprocessed(rt, raw, fit_regions, post, session.rate)
        if every_shape:
            pred = np.full_like(truth, np.nan)
            pred[:, cols] = fitted
            preds.append(pred[mask])
        else:
            preds.append(fitted[mask])
        flag_rows.append(_flag_rows(rt, encoded, raw, known.takes[take][0], mask, fit_regions, fitted))
        mid = _triples(fitted[:, sel], mask)
        d2_pred.append(_second_difference(fitted[:, sel])[mid])
        d2_truth.append(known.takes[take][1][mid])
        if rt.has_std:
            stds.append(rt.predict_std(session.takes[take][mask])[:, cols])
    pred, truth = np.concatenate(preds), known.rows
    layout, at = (rt.layout, cols) if every_shape else (None, sel)  # else pred and truth hold the fitted columns
    p2, t2 = np.concatenate(d2_pred), np.concatenate(d2_truth)
    out = {
        "takes": list(parts),
        "n_frames": int(len(truth)),
        "n_predicted": int(np.isfinite(pred[:, at]).all(axis=1).sum()),
        "mse": _mse_table(pred, truth, at, layout, fit_regions),
        "baseline_mse": _baseline_mse(known, train_weights, cols, at, layout, fit_regions),
        "smoothness": {
            "pred": float(np.mean(np.abs(p2))) if p2.size else None,
            "truth": float(np.mean(np.abs(t2))) if t2.size else None,
            "ratio": float(np.mean(np.abs(p2)) / np.mean(np.abs(t2))) if t2.size and np.any(t2) else None,
            "n_triples": int(len(p2)),
        },
    }
    rows = np.isfinite(pred[:, at]).all(axis=1)
    out["active_weights"] = {"pred": active_weights(pred[rows][:, at]), "truth": active_weights(truth[rows][:, at])}
    out["flags"] = _flag_metrics(flag_rows, fit_regions)
    if stds:
        std = np.concatenate(stds)
        err = np.abs(pred[:, at] - truth[:, at])
        ok = np.isfinite(std) & np.isfinite(err)
        out["std"] = {"mean": float(std[ok].mean()), "within_2std": float(np.mean(err[ok] <= 2 * std[ok]))}
    return out


def _flag_rows(rt, encoded, fitted, truth, mask, fit_regions, measured=None) -> dict[str, tuple]:
    """region -> (extrapolated or None, pinned, squared error per frame) over the take's counted frames with a
    prediction of the region; `fitted` (the raw output, which the flags read), `measured` (the postprocessed
    output the errors are of; default `fitted`) and `truth` hold the fitted regions' shapes side by side."""
    measured = fitted if measured is None else measured
    far = extrapolation.extrapolated(rt, {r: encoded[r] for r in fit_regions})
    offsets = np.cumsum([0] + [len(rt.region_shapes_[r]) for r in fit_regions])
    local = {r: np.arange(offsets[i], offsets[i + 1]) for i, r in enumerate(fit_regions)}
    pinned = extrapolation.pinned(fitted, local)
    out = {}
    for r in fit_regions:
        rows = mask & np.isfinite(fitted[:, local[r]]).all(axis=1)
        err = np.mean((measured[rows][:, local[r]] - truth[rows][:, local[r]]) ** 2, axis=1)
        out[r] = (far[r][rows] if r in far else None, pinned[r][rows], err)
    return out


def _flag_metrics(flag_rows: list[dict], fit_regions: list[str]) -> dict:
    """The "flags" entry: per region, the fractions flagged and the MSE over flagged and unflagged frames."""
    out = {}
    for r in fit_regions:
        parts = [take[r] for take in flag_rows]
        pin = np.concatenate([p[1] for p in parts])
        err = np.concatenate([p[2] for p in parts])
        far = None if any(p[0] is None for p in parts) else np.concatenate([p[0] for p in parts])
        flagged = pin | (far if far is not None else False)
        out[r] = {
            "n_frames": int(len(pin)),
            "extrapolated": None if far is None or not len(pin) else float(far.mean()),
            "pinned": float(pin.mean()) if len(pin) else None,
            "n_flagged": int(flagged.sum()),
            "mse_flagged": float(err[flagged].mean()) if flagged.any() else None,
            "mse_unflagged": float(err[~flagged].mean()) if (~flagged).any() else None,
        }
    return out


def _postprocessed(rt: Retargeter, fitted: np.ndarray, fit_regions: list[str], post, rate: float) -> np.ndarray:
    """The take's fitted-shape predictions (`_decoded`) postprocessed, each region's shapes as one group."""
    if post is None or post.name == "none":
        return fitted
    offsets = np.cumsum([0] + [len(rt.region_shapes_[r]) for r in fit_regions])
    return post.apply(fitted, rate, [np.arange(a, b) for a, b in zip(offsets[:-1], offsets[1:])])


def _decoded(rt: Retargeter, encoded: dict[str, np.ndarray], fit_regions: list[str]) -> np.ndarray:
    """The fitted regions' predicted weights, their shapes side by side in `fit_regions` order: the columns
    `cols` of rt.decode_weights(rt.predict_encoded(encoded)), the same arithmetic on those columns only."""
    outputs = rt.predict_encoded({r: encoded[r] for r in fit_regions})
    lo = 0.0 if rt.scale is None else rt.scale[0]
    return np.concatenate([(outputs[r] - lo) / rt.target_gain for r in fit_regions], axis=1)


def _truth(parts: dict, cols: np.ndarray, every_shape: bool, shared: TruthInputs | None) -> _Truth:
    """The truth of the counted frames for fitted shapes `cols`; shared by the trials of a group that fit them."""
    key = (every_shape, cols.tobytes())
    if shared is not None and key in shared.truths:
        return shared.truths[key]
    takes, rows = {}, []
    for take, (truth, mask) in parts.items():
        takes[take] = (truth[:, cols], _second_difference(truth[:, cols]))
        rows.append(truth[mask] if every_shape else np.ascontiguousarray(truth[mask][:, cols]))
    known = _Truth(takes, np.concatenate(rows))
    if shared is not None:
        shared.truths[key] = known
    return known


def _baseline_mse(known: _Truth, train_weights, cols, at, layout, fit_regions) -> dict[str, float]:
    """The MSE table of the training-mean baseline (the same for every trial of a group fitted on the same
    training frames: computed once per mean)."""
    mean = np.asarray(train_weights, dtype=float).mean(axis=0, keepdims=True)
    key = mean.tobytes()
    if key not in known.baselines:
        n = len(known.rows)
        baseline = np.repeat(mean, n, axis=0) if layout is not None else np.repeat(mean[:, cols], n, axis=0)
        known.baselines[key] = _mse_table(baseline, known.rows, at, layout, fit_regions)
    return dict(known.baselines[key])


def _triples(pred: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Which triples of consecutive frames (by middle frame) are counted frames with a finite prediction."""
    ok = mask & np.isfinite(pred).all(axis=1)
    return ok[1:-1] & ok[:-2] & ok[2:]


def _second_difference(w: np.ndarray) -> np.ndarray:
    """w[t+1] - 2 w[t] + w[t-1] for every middle frame t."""
    return w[2:] - 2 * w[1:-1] + w[:-2]


def _mse_table(pred, truth, cols, layout, fit_regions) -> dict[str, float]:
    if layout is not None:
        return region_mse(pred, truth, layout)
    # one region fitted (region=...): its shapes only, "overall" = that region (as the labelled-frame table)
    ok = np.isfinite(pred[:, cols]).all(axis=1)
    value = float(np.mean((pred[ok][:, cols] - truth[ok][:, cols]) ** 2)) if ok.any() else float("nan")
    return {fit_regions[0]: value, "overall": value}
