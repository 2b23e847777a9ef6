"""Per-region preprocessing (Costigan et al. 2014, sec. 4.1): standardise -> PCA (+ whitening) -> scaling.

Each step is a scikit-learn transformer with an exact `inverse_transform`, fitted on the training frames only,
so validation, test and retargeted clips land in the same space. Learned state is numpy arrays and ints.

NaN policy: `fit` refuses NaN (a training frame with missing markers is a data problem the pipeline reports);
`transform` propagates it: a frame whose region markers are missing becomes a NaN output row instead of
crashing the clip (PCA spreads a NaN in any input column over the whole output row).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import (
    BaseEstimator,
    ClassNamePrefixFeaturesOutMixin,
    OneToOneFeatureMixin,
    TransformerMixin,
)
from sklearn.pipeline import Pipeline
from sklearn.utils.validation import check_is_fitted, validate_data

from retarget_lab.errors import RetargetError

EPS = np.finfo(float).eps


def _check_fit(est: BaseEstimator, X: np.ndarray) -> np.ndarray:
    X = validate_data(est, X, dtype=np.float64, ensure_all_finite="allow-nan", reset=True)
    bad = np.flatnonzero(~np.isfinite(X).all(axis=1))
    if len(bad):
        first = ", ".join(map(str, bad[:5])) + (", ..." if len(bad) > 5 else "")
        raise RetargetError("data", f"NaN in training frames: {len(bad)} of {len(X)} rows (rows {first})")
    return X


def _check_transform(est: BaseEstimator, X: np.ndarray) -> np.ndarray:
    check_is_fitted(est)
    return validate_data(est, X, dtype=np.float64, ensure_all_finite="allow-nan", reset=False)


class _Transform(TransformerMixin, BaseEstimator):
    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = True  # transform propagates NaN rows; fit rejects them with RetargetError
        return tags


class Standardizer(OneToOneFeatureMixin, _Transform):
    """z = (x - mean_) / scale_, with the population std (ddof=0), like sklearn's StandardScaler.

    A constant column (std zero up to rounding: std <= n * eps * |mean|) gets scale_ 1, so it maps to 0
    instead of inf/NaN, and the inverse stays exact.
    """

    def fit(self, X: np.ndarray, y: object = None) -> Standardizer:
        X = _check_fit(self, X)
        self.mean_ = X.mean(axis=0)
        std = X.std(axis=0)
        self.scale_ = np.where(std <= len(X) * EPS * np.abs(self.mean_), 1.0, std)
        return self

    def transform(self, X: np.ndarray) -> np.ndarray:
        X = _check_transform(self, X)
        return (X - self.mean_) / self.scale_

    def inverse_transform(self, X: np.ndarray) -> np.ndarray:
        check_is_fitted(self)
        return np.asarray(X, dtype=float) * self.scale_ + self.mean_


class PCAReducer(ClassNamePrefixFeaturesOutMixin, _Transform):
    """PCA by SVD of the centred data: z = (x - mean_) @ components_.T, divided by sqrt(explained_variance_)
    when whitening (sklearn's convention, ddof=1 variance), so each kept component has unit variance on train.

    variance: keep the smallest k whose cumulative explained-variance ratio exceeds the threshold, counted
    exactly as sklearn's PCA(n_components=variance) does; 1.0 keeps all min(n_samples, n_features)
    components (sklearn rejects 1.0; this is its PCA(n_components=None)). n_components (int) overrides
    variance; both None keeps all components.

    Signs are deterministic (sklearn's svd_flip with u_based_decision=False): the largest-magnitude entry of
    each component is positive, so refitting on the same data gives the same result.

    Components whose variance is zero up to rounding (e.g. the last one when n_samples <= n_features: centring
    removes one degree of freedom) are not whitened (scale 1): dividing rounding noise by ~1e-15 would turn it
    into huge garbage inputs. The inverse is exact when no components are dropped, a projection otherwise.
    """

    def __init__(self, variance: float | None = 0.85, n_components: int | None = None, whiten: bool = True):
        self.variance = variance
        self.n_components = n_components
        self.whiten = whiten

    def fit(self, X: np.ndarray, y: object = None) -> PCAReducer:
        if self.variance is not None and not 0 < self.variance <= 1:
            raise RetargetError("preprocess.pca_variance", f"must be in (0, 1], got {self.variance}")
        X = _check_fit(self, X)
        n, d = X.shape
        if n < 2:
            raise RetargetError("preprocess.pca", f"needs at least 2 training samples, got {n} sample")
        self.mean_ = X.mean(axis=0)
        U, S, Vt = np.linalg.svd(X - self.mean_, full_matrices=False)
        signs = np.sign(Vt[np.arange(len(Vt)), np.abs(Vt).argmax(axis=1)])
        Vt *= signs[:, None]
        variance = S**2 / (n - 1)
        total = variance.sum()
        ratio = variance / total if total > 0 else np.zeros_like(variance)

        k_max = min(n, d)
        if self.n_components is not None:
            k = int(self.n_components)
            if not 1 <= k <= k_max:
                limit = f"{n} training samples" if n <= d else f"{d} features"
                raise RetargetError(
                    "preprocess.pca_components",
                    f"asks for {self.n_components} components but the region has only {limit} (at most {k_max})",
                )
        elif self.variance is None or self.variance == 1:
            k = k_max
        else:  # as sklearn (side="right"): the cumulative ratio strictly exceeds the threshold
            k = min(int(np.searchsorted(np.cumsum(ratio), self.variance, side="right")) + 1, k_max)

        self.n_components_ = k
        self.components_ = Vt[:k]
        self.explained_variance_ = variance[:k]
        self.explained_variance_ratio_ = ratio[:k]
        tiny = variance[:k] <= max(n, d) * EPS * variance[0]
        self.scale_ = np.where(tiny, 1.0, np.sqrt(variance[:k])) if self.whiten else np.ones(k)
        self._n_features_out = k  # for get_feature_names_out: pcareducer0, pcareducer1, ...
        return self

    def transform(self, X: np.ndarray) -> np.ndarray:
        X = _check_transform(self, X)
        return (X - self.mean_) @ self.components_.T / self.scale_

    def inverse_transform(self, X: np.ndarray) -> np.ndarray:
        check_is_fitted(self)
        return (np.asarray(X, dtype=float) * self.scale_) @ self.components_ + self.mean_


class RangeScaler(OneToOneFeatureMixin, _Transform):
    """Min-max scaling to feature_range = (lo, hi), fitted on train: y = lo + (x - data_min_) * scale_.

    Used for the PCA coefficients (inputs) and for the blendshape weights (targets) alike. The paper scales to
    the sigmoid range [0, 1] or the tanh range [-1, 1]. feature_range None is the identity. A constant column
    maps to lo (scale_ 0) and inverts back to its constant. Unseen data may fall outside the range (no
    clipping).
    """

    def __init__(self, feature_range: tuple[float, float] | None = (0, 1)):
        self.feature_range = feature_range

    def fit(self, X: np.ndarray, y: object = None) -> RangeScaler:
        if self.feature_range is not None:
            fr = tuple(self.feature_range)
            if len(fr) != 2 or not fr[0] < fr[1]:
                raise RetargetError("preprocess.scale", f"feature_range must be increasing (lo, hi), got {list(fr)}")
        X = _check_fit(self, X)
        lo, hi = self._range()
        self.data_min_ = X.min(axis=0)
        self.data_range_ = X.max(axis=0) - self.data_min_
        if self.feature_range is None:
            self.data_min_ = np.zeros(X.shape[1])
            self.data_range_ = np.ones(X.shape[1])
        const = self.data_range_ == 0
        self.scale_ = np.where(const, 0.0, (hi - lo) / np.where(const, 1.0, self.data_range_))
        return self

    def transform(self, X: np.ndarray) -> np.ndarray:
        X = _check_transform(self, X)
        return self._range()[0] + (X - self.data_min_) * self.scale_

    def inverse_transform(self, X: np.ndarray) -> np.ndarray:
        check_is_fitted(self)
        lo, hi = self._range()
        return self.data_min_ + (np.asarray(X, dtype=float) - lo) * (self.data_range_ / (hi - lo))

    def _range(self) -> tuple[float, float]:
        return (
            (0.0, 1.0) if self.feature_range is None else (float(self.feature_range[0]), float(self.feature_range[1]))
        )


def make_region_transform(
    standardise: bool = True,
    pca_variance: float | None = 0.85,
    pca_components: int | None = None,
    whiten: bool = True,
    scale: tuple[float, float] | None = (0, 1),
) -> Pipeline:
    """The paper's per-region input transform: [standardise] -> [pca] -> scale (steps named so).

    standardise False skips standardisation; pca_variance and pca_components both None skip PCA; scale None
    keeps a `scale` step that is the identity, so the pipeline always has at least one step.
    """
    steps = []
    if standardise:
        steps.append(("standardise", Standardizer()))
    if pca_variance is not None or pca_components is not None:
        steps.append(("pca", PCAReducer(variance=pca_variance, n_components=pca_components, whiten=whiten)))
    steps.append(("scale", RangeScaler(feature_range=scale)))
    return Pipeline(steps)
