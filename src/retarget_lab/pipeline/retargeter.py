"""The retargeting pipeline: markers in, blendshape weights out.

    frames (n, M, 3) --stabilise--> aligned --split by region--> (n, 3 m_r) per region
        --standardise, PCA, whiten, scale--> X_r --model_r--> Y_r --unscale--> weights of region r
    regions re-assembled --> (n, B) weights

Every transform is fitted on the training frames only and then applied unchanged to validation frames, test
frames and whole clips, as in the paper (section 4.1). One model is fitted per region.

Targets are scaled with the *known* range of a blendshape weight, [0, 1] -> `scale`, not with the training
minimum and maximum: a shape that peaks at 0.6 in the training poses is not stretched, a shape that never moves
in training does not divide by zero, and an MSE in model units is the MSE in weight units times a constant
(`target_gain ** 2`), so curves and selections can be read in weight units.

The preprocessing keywords default to the `preprocess` config the app runs by default (conf/preprocess/paper.yaml,
read by `retarget_lab.defaults`): one place holds the paper's settings for the pipeline, the API and the app.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping

import numpy as np
from sklearn.base import clone

from retarget_lab.defaults import group_defaults
from retarget_lab.errors import RetargetError
from retarget_lab.pipeline import extrapolation
from retarget_lab.pipeline.plausibility import fit_plausibility
from retarget_lab.pipeline.preprocess import make_region_transform
from retarget_lab.pipeline.session import Layout
from retarget_lab.pipeline.stabilise import RigidFit, Stabiliser

MIN_RIGID = 3
TRAINING_INPUTS = ("centres_", "X_fit_", "X_train_")  # RBFN, kernel ridge, GP: their encoded training poses
PREPROCESS = group_defaults("preprocess")  # the `preprocess.*` defaults (conf/preprocess/paper.yaml)


class Retargeter:
    """Stabilisation, per-region transforms and per-region models, fitted together on training frames.

    `models` is one estimator (cloned for every region) or a mapping region -> estimator (the paper's final
    system uses a different ANN topology per region). Preprocessing keywords are the `preprocess.*` options.
    """

    def __init__(
        self,
        layout: Layout,
        models,
        *,
        regions: bool = PREPROCESS["regions"],
        stabilise: bool = PREPROCESS["stabilise"],
        refine_iterations: int = PREPROCESS["refine_iterations"],
        standardise: bool = PREPROCESS["standardise"],
        pca_variance: float | None = PREPROCESS["pca_variance"],
        pca_components: int | None = PREPROCESS["pca_components"],
        whiten: bool = PREPROCESS["whiten"],
        scale: tuple[float, float] | None = PREPROCESS["scale"],
    ) -> None:
        self.layout = layout if regions else layout.whole_face()
        self.models = models
        self.stabilise = stabilise
        self.refine_iterations = refine_iterations
        self.transform_options = dict(
            standardise=standardise,
            pca_variance=pca_variance,
            pca_components=pca_components,
            whiten=whiten,
            scale=None if scale is None else tuple(scale),
        )
        self.scale = None if scale is None else (float(scale[0]), float(scale[1]))
        self._check_layout()

    # ------------------------------------------------------------------ layout
    def _check_layout(self) -> None:
        if not self.layout.marker_names:
            raise RetargetError("data", "the marker set is empty")
        for region in self.layout.regions:
            if not self.layout.markers_in(region):
                raise RetargetError("preprocess.regions", f"region {region!r} has blendshapes but no markers")
        self.rigid_index_ = self.layout.marker_index(list(self.layout.rigid_markers))
        self.region_markers_ = {r: self.layout.marker_index(self.layout.markers_in(r)) for r in self.layout.regions}
        self.region_shapes_ = {r: self.layout.shape_index(self.layout.shapes_in(r)) for r in self.layout.regions}

    @property
    def regions(self) -> list[str]:
        return self.layout.regions

    def estimator(self, region: str):
        """The unfitted estimator `models` gives `region` (the one estimator, or the mapping's entry)."""
        return self.models[region] if isinstance(self.models, Mapping) else self.models

    @property
    def target_gain(self) -> float:
        """Model-space units per weight unit: MSE_model = target_gain**2 * MSE_weights."""
        return 1.0 if self.scale is None else self.scale[1] - self.scale[0]

    # ------------------------------------------------------------------ fitting
    def fit(self, frames: np.ndarray, weights: np.ndarray, eval_sets=None, callback=None) -> Retargeter:
        self.fit_preprocessing(frames)
        inputs = self.encode(frames)
        targets = self.encode_weights(weights)
        evals = {k: (self.encode(f), self.encode_weights(w)) for k, (f, w) in (eval_sets or {}).items()}
        self.fit_models(inputs, targets, evals, callback)
        return self

    def fit_preprocessing(self, frames: np.ndarray) -> Retargeter:
        """Fit the stabiliser and every region's input transform on training frames (no NaN allowed)."""
        frames = np.asarray(frames, dtype=float)
        bad = ~np.isfinite(frames).all(axis=(1, 2))
        if bad.any():
            raise RetargetError("data", f"NaN in {bad.sum()} training frame(s) (first: #{np.flatnonzero(bad)[0]})")
        self.stabiliser_ = None
        if self.stabilise:
            self.stabiliser_ = Stabiliser(
                rigid_index=list(self.rigid_index_),
                refine_iterations=self.refine_iterations,
                min_rigid=MIN_RIGID,
            ).fit(frames)
        aligned = self.align(frames)
        if np.isnan(aligned).all(axis=(1, 2)).any():
            first = int(np.flatnonzero(np.isnan(aligned).all(axis=(1, 2)))[0])
            raise RetargetError("data", f"training frame #{first} cannot be stabilised: its rigid markers disagree")
        # What the training frames make plausible (inference.plausibility): checked on every retargeted take.
        # A rigid marker the frame's fit left out as inconsistent says nothing about where it belongs.
        trusted = aligned.copy()
        if self.stabiliser_ is not None:
            fit = self.stabiliser_.rigid_fit(frames)
            trusted[:, self.rigid_index_] = np.where(fit.used[..., None], aligned[:, self.rigid_index_], np.nan)
            never = np.isnan(trusted).all(axis=(0, 2))  # left out of every fit (a sliding marker): all it has
            trusted[:, never] = aligned[:, never]
        self.marker_mean_, self.marker_spread_ = fit_plausibility(trusted)
        self.transforms_ = {}
        for region, idx in self.region_markers_.items():
            x = aligned[:, idx].reshape(len(aligned), -1)
            self.transforms_[region] = make_region_transform(**self.transform_options).fit(x)
        return self

    def fit_models(
        self,
        inputs: dict,
        targets: dict,
        evals: Mapping | None = None,
        callback: Callable | None = None,
        fit_params: Mapping[str, dict] | None = None,
    ) -> Retargeter:
        """Fit one model per region on encoded inputs and targets; `evals` = {split: (inputs, targets)};
        `fit_params`: region -> extra keywords of its model's fit (blendfit's rig forward model)."""
        self.models_ = {}
        for region in inputs:  # usually every region; the paper's ANN search fits one at a time
            model = clone(self.estimator(region))
            kwargs = {}
            accepts = inspect.signature(model.fit).parameters
            if evals and "eval_set" in accepts:
                kwargs["eval_set"] = {k: (x[region], y[region]) for k, (x, y) in evals.items()}
            if callback is not None and "callback" in accepts:
                kwargs["callback"] = _bind_region(callback, region)
            kwargs.update((fit_params or {}).get(region, {}))
            self.models_[region] = model.fit(inputs[region], targets[region], **kwargs)
        return self.calibrate_extrapolation(inputs)

    def calibrate_extrapolation(self, inputs: Mapping[str, np.ndarray] | None = None) -> Retargeter:
        """The extrapolation flags' calibration (inference.extrapolation) from the fitted models' training
        inputs: the models' own, or `inputs` (region -> encoded training inputs) for a model that keeps none."""
        self.extrapolation_limit_, self.extrapolation_poses_ = extrapolation.calibrate(self.models_, inputs)
        return self

    def adopt_preprocessing(
        self,
        stabiliser: Stabiliser | None,
        transforms: Mapping,
        marker_mean: np.ndarray | None = None,
        marker_spread: np.ndarray | None = None,
    ) -> Retargeter:
        """Take preprocessing fitted elsewhere, as `fit_preprocessing` would have fitted it: the stabiliser (None
        exactly when `stabilise` is off), one fitted transform per region, and the plausibility statistics (None
        for a model saved before they existed). Used by a population job (trials that share their data and
        preprocessing share one fit) and by the model loader."""
        if (stabiliser is None) == self.stabilise:
            raise RetargetError("stabiliser", "must be given exactly when preprocess.stabilise is true")
        if set(transforms) != set(self.regions):
            raise RetargetError("transforms", f"regions {sorted(transforms)} do not match the layout's {self.regions}")
        self.stabiliser_ = stabiliser
        self.transforms_ = dict(transforms)
        self.marker_mean_, self.marker_spread_ = marker_mean, marker_spread
        return self

    def adopt_models(self, models: Mapping, inputs: Mapping[str, np.ndarray] | None = None) -> Retargeter:
        """Take models fitted elsewhere, region -> fitted estimator (as `fit_models` leaves them; a region left
        out predicts NaN): a population's trained networks, or a loaded model's. `inputs`: their encoded
        training inputs, for the extrapolation calibration of a model that keeps none (the ANN)."""
        unknown = sorted(set(models) - set(self.regions))
        if unknown:
            raise RetargetError("models", f"region {unknown[0]!r} is not in the layout")
        self.models_ = dict(models)
        return self.calibrate_extrapolation(inputs)

    def rebuild_plausibility(self) -> int | None:
        """Rebuild `marker_mean_` / `marker_spread_` for a model saved without them, from the training poses
        its models keep (the RBFN's centres, kernel ridge's and the GP's inputs), mapped back through each
        region's transforms, the rigid markers on the stabiliser's reference; returns how many poses, or None
        when a region's model keeps none (the ANN). The means come back exact (the PCA keeps the mean); the
        PCA keeps part of each pose only, so a range is about the original one (median 0.96 of it, at most
        0.33 mm wider, on the embedded session; tests/unit/test_rigid_check.py)."""
        if self.stabiliser_ is None or set(getattr(self, "models_", {})) != set(self.regions):
            return None
        inputs = {
            r: next((getattr(m, a) for a in TRAINING_INPUTS if hasattr(m, a)), None) for r, m in self.models_.items()
        }
        if any(x is None for x in inputs.values()) or len({len(x) for x in inputs.values()}) != 1:
            return None
        n = len(next(iter(inputs.values())))
        aligned = np.full((n, len(self.layout.marker_names), 3), np.nan)
        for region, x in inputs.items():
            idx = self.region_markers_[region]
            aligned[:, idx] = self.transforms_[region].inverse_transform(np.asarray(x)).reshape(n, len(idx), 3)
        aligned[:, self.rigid_index_] = self.stabiliser_.reference_
        if not np.isfinite(aligned).all():
            return None
        self.marker_mean_, self.marker_spread_ = fit_plausibility(aligned)
        return n

    # ------------------------------------------------------------------ encoding
    def align(self, frames: np.ndarray) -> np.ndarray:
        """Stabilised frames; frames with fewer than 3 visible rigid markers come back all-NaN."""
        frames = np.asarray(frames, dtype=float)
        if self.stabiliser_ is None:
            return frames.copy()
        return self.stabiliser_.transform(frames)

    def rigid_fit(self, frames: np.ndarray) -> RigidFit | None:
        """Each frame's rigid fit with every rigid marker's residual (pipeline.stabilise); None unstabilised."""
        return None if self.stabiliser_ is None else self.stabiliser_.rigid_fit(np.asarray(frames, dtype=float))

    def unstable_frames(self, frames: np.ndarray) -> np.ndarray:
        """Boolean mask of frames that cannot be stabilised: fewer than 3 visible rigid markers that agree."""
        fit = self.rigid_fit(frames)
        return np.zeros(len(frames), dtype=bool) if fit is None else fit.unstable

    def encode(self, frames: np.ndarray) -> dict[str, np.ndarray]:
        """Per-region model inputs; a row is NaN where any of the region's markers is missing."""
        aligned = self.align(frames)
        return {
            r: self.transforms_[r].transform(aligned[:, idx].reshape(len(aligned), -1))
            for r, idx in self.region_markers_.items()
        }

    def encode_weights(self, weights: np.ndarray) -> dict[str, np.ndarray]:
        weights = np.asarray(weights, dtype=float)
        lo = 0.0 if self.scale is None else self.scale[0]
        return {r: lo + self.target_gain * weights[:, idx] for r, idx in self.region_shapes_.items()}

    def decode_weights(self, outputs: Mapping[str, np.ndarray], n: int) -> np.ndarray:
        lo = 0.0 if self.scale is None else self.scale[0]
        weights = np.full((n, len(self.layout.shape_names)), np.nan)
        for region, idx in self.region_shapes_.items():
            weights[:, idx] = (outputs[region] - lo) / self.target_gain
        return weights

    # ------------------------------------------------------------------ prediction
    def predict_encoded(self, inputs: Mapping[str, np.ndarray], sequence: bool = False) -> dict[str, np.ndarray]:
        """Model outputs per region; rows whose inputs are not finite stay NaN (never invented), and so does a
        region without a fitted model (an experiment that fitted one region only). `sequence`: the rows are
        a take's consecutive frames; a model with `predict_sequence` (blendfit's temporal term) solves each
        run of finite rows as one sequence."""
        outputs = {}
        for region, x in inputs.items():
            n_out = len(self.region_shapes_[region])
            y = np.full((len(x), n_out), np.nan)
            ok = np.isfinite(x).all(axis=1)
            model = self.models_.get(region)
            if ok.any() and model is not None and sequence and hasattr(model, "predict_sequence"):
                for start, stop in _runs(ok):
                    y[start:stop] = np.asarray(model.predict_sequence(x[start:stop])).reshape(stop - start, n_out)
            elif ok.any() and model is not None:
                y[ok] = np.asarray(model.predict(x[ok])).reshape(ok.sum(), n_out)
            outputs[region] = y
        return outputs

    @property
    def has_std(self) -> bool:
        """Whether every fitted region's model gives a predictive standard deviation (the GP's predict_std)."""
        return bool(self.models_) and all(hasattr(m, "predict_std") for m in self.models_.values())

    def predict_std(self, frames: np.ndarray) -> np.ndarray:
        """(n, B) predictive standard deviations in weight units (models with predict_std only; NaN where the
        prediction is NaN). A std scales with the targets' gain, without their offset."""
        if not self.has_std:
            raise RetargetError("model", "only a model with a predictive std (model=gp) gives one")
        inputs = self.encode(np.asarray(frames, dtype=float))
        std = np.full((len(frames), len(self.layout.shape_names)), np.nan)
        for region, x in inputs.items():
            ok = np.isfinite(x).all(axis=1)
            idx = self.region_shapes_[region]
            if ok.any() and region in self.models_:
                rows = np.flatnonzero(ok)
                std[np.ix_(rows, idx)] = np.asarray(self.models_[region].predict_std(x[ok])).reshape(ok.sum(), -1)
        return std / self.target_gain

    def predict(self, frames: np.ndarray) -> np.ndarray:
        """(n, M, 3) marker frames -> (n, B) blendshape weights (NaN for a region whose markers are missing)."""
        frames = np.asarray(frames, dtype=float)
        return self.decode_weights(self.predict_encoded(self.encode(frames)), len(frames))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of every run of True in `mask`."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def _bind_region(callback: Callable, region: str) -> Callable:
    def region_callback(epoch, train_mse, eval_mse=None):
        return callback(region, epoch, train_mse, eval_mse)

    return region_callback
