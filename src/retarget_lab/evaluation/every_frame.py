"""Every-frame evaluation: where a session knows the true weights of every frame (the embedded clips, the rig
take, a session folder's optional truth/ files), a run is also measured on every frame of the performance,
not only on its 9 labelled test frames.

Which frames count (`performance_truth`): every frame of a take with per-frame truth, except
- a take's frames whose block split is "train" when the session gives a per-frame split (`meta["splits"]`, the
  rig session's blocks; a truth file's `split` column), so frames the model was fitted near are left out;
- without a per-frame split, a take that holds training labels (the embedded session's FACS pose take: the
  poses, not a performance).

What is reported (`every_frame_metrics`, metrics.json key "every_frame"), in weight units, on the model's raw
output (no gap filling, filter or clipping: the same predictions as the labelled-frame MSE):
- mse: per region and overall, over the counted frames whose region's markers are all visible, and the same
  for the training-mean baseline;
- smoothness: the mean absolute second difference |w[t+1] - 2 w[t] + w[t-1]| of the predicted curves over
  every shape and every three consecutive counted frames with a prediction, beside the truth's on the same
  frames, and their ratio (1: as smooth as the truth; 5: five times the frame-to-frame jitter);
- for a model with a predictive std (model=gp): its mean, and the fraction of weights within 2 std of the
  truth (0.95 for a calibrated Gaussian).
"""

from __future__ import annotations

import numpy as np

from retarget_lab.data.session import CaptureSession
from retarget_lab.errors import RetargetError
from retarget_lab.evaluation.mse import region_mse
from retarget_lab.pipeline.retargeter import Retargeter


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


def truth_inputs(rt: Retargeter, session: CaptureSession) -> dict[str, dict[str, np.ndarray]]:
    """take -> rt.encode(its frames), for the takes every_frame_metrics measures. Encoding (stabilising and
    reducing every frame) is most of the pass's cost and depends on the preprocessing only, so a caller that
    measures many models fitted on one preprocessing (a population job's trials) encodes once and passes it."""
    return {take: rt.encode(session.takes[take]) for take in performance_truth(session)}


def every_frame_metrics(
    rt: Retargeter,
    session: CaptureSession,
    fit_regions: list[str],
    train_weights: np.ndarray,
    inputs: dict[str, dict[str, np.ndarray]] | None = None,
) -> dict | None:
    """The "every_frame" entry of metrics.json (see the module docstring), or None without per-frame truth.
    `inputs`: the takes' encoded frames (`truth_inputs`) when the caller already has them."""
    parts = performance_truth(session)
    if not parts:
        return None
    cols = np.concatenate([rt.region_shapes_[r] for r in fit_regions])
    layout = rt.layout if fit_regions == rt.regions else None
    preds, truths, d2_pred, d2_truth, stds = [], [], [], [], []
    for take, (truth, mask) in parts.items():
        pred = np.full_like(truth, np.nan)
        encoded = rt.encode(session.takes[take]) if inputs is None else inputs[take]
        pred[:, cols] = rt.decode_weights(rt.predict_encoded(encoded), len(pred))[:, cols]  # = rt.predict(frames)
        preds.append(pred[mask])
        truths.append(truth[mask])
        p2, t2 = _second_differences(pred[:, cols], truth[:, cols], mask)
        d2_pred.append(p2)
        d2_truth.append(t2)
        if rt.has_std:
            stds.append(rt.predict_std(session.takes[take][mask])[:, cols])
    pred, truth = np.concatenate(preds), np.concatenate(truths)
    baseline = np.repeat(np.asarray(train_weights, dtype=float).mean(axis=0, keepdims=True), len(truth), axis=0)
    p2, t2 = np.concatenate(d2_pred), np.concatenate(d2_truth)
    out = {
        "takes": list(parts),
        "n_frames": int(len(truth)),
        "n_predicted": int(np.isfinite(pred[:, cols]).all(axis=1).sum()),
        "mse": _mse_table(pred, truth, cols, layout, fit_regions),
        "baseline_mse": _mse_table(baseline, truth, cols, layout, fit_regions),
        "smoothness": {
            "pred": float(np.mean(np.abs(p2))) if p2.size else None,
            "truth": float(np.mean(np.abs(t2))) if t2.size else None,
            "ratio": float(np.mean(np.abs(p2)) / np.mean(np.abs(t2))) if t2.size and np.any(t2) else None,
            "n_triples": int(len(p2)),
        },
    }
    if stds:
        std = np.concatenate(stds)
        err = np.abs(pred[:, cols] - truth[:, cols])
        ok = np.isfinite(std) & np.isfinite(err)
        out["std"] = {"mean": float(std[ok].mean()), "within_2std": float(np.mean(err[ok] <= 2 * std[ok]))}
    return out


def _second_differences(pred: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|w[t+1] - 2 w[t] + w[t-1]| rows of prediction and truth, over the triples of consecutive counted frames
    where the prediction is finite at all three."""
    ok = mask & np.isfinite(pred).all(axis=1)
    mid = ok[1:-1] & ok[:-2] & ok[2:]

    def d2(w):
        return (w[2:] - 2 * w[1:-1] + w[:-2])[mid]

    return d2(pred), d2(truth)


def _mse_table(pred, truth, cols, layout, fit_regions) -> dict[str, float]:
    if layout is not None:
        return region_mse(pred, truth, layout)
    # one region fitted (region=...): its shapes only, "overall" = that region (as the labelled-frame table)
    ok = np.isfinite(pred[:, cols]).all(axis=1)
    value = float(np.mean((pred[ok][:, cols] - truth[ok][:, cols]) ** 2)) if ok.any() else float("nan")
    return {fit_regions[0]: value, "overall": value}
