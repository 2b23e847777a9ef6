"""blendfit: a model-based solver, marker displacements -> blendshape weights by a bounded least-squares
solve per frame through a linear forward model (retarget_lab.models.forward), with the terms of NVIDIA's
Audio2Face-3D SDK blendshape solver. Per frame, with w in [0, 1]:

    E(w) = |D w - (x - neutral)|^2 / s + l1 sum(w) + l2 |w|^2 + temporal |w - w_prev|^2
           + symmetry sum_pairs (w_left - w_right)^2 + exclusion sum_pairs w_a w_b

s is the mean squared column norm of D (mm^2 per unit weight^2), so the data term's curvature is 1 on average
whatever the face's size and the other weights act on that unit scale. With w >= 0 the L1 term is linear and
folds into the linear part. E = 1/2 w'Hw - g'w + c with H shared by every frame; H = L L' (Cholesky) makes
each frame `scipy.optimize.lsq_linear(L', L^-1 g, bounds=(0, 1), method="bvls")`, and a frame whose
unconstrained solution already lies in [0, 1] (computed for all frames in one batched solve) is exact as it is.

`predict` solves every frame on its own (no temporal term: rows are independent samples, as scikit-learn
expects); `predict_sequence` solves consecutive frames of a take: with solve="frame" frame by frame with the
temporal pull toward the previous frame's solution (causal, as the SDK), with solve="take" the whole take at
once by L-BFGS-B (scipy) with the temporal term as a first difference and `roughness` x the second difference.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from scipy.optimize import Bounds, lsq_linear, minimize
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from retarget_lab.checks import check_params
from retarget_lab.errors import RetargetError
from retarget_lab.models import params
from retarget_lab.models.forward import fit_forward
from retarget_lab.pipeline.naming import NOT_HALVES, to_camel


def symmetry_pairs(names) -> np.ndarray:
    """(q, 2) indices of each Left shape and its Right partner among `names`, in any naming convention."""
    camel = [to_camel(str(n)) for n in names]
    where = {n: i for i, n in enumerate(camel)}
    pairs = [
        (i, where[n[: -len("Left")] + "Right"])
        for i, n in enumerate(camel)
        if n.endswith("Left") and n not in NOT_HALVES and n[: -len("Left")] + "Right" in where
    ]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def named_pairs(names, pairs) -> np.ndarray:
    """(r, 2) indices of the given name pairs that are both among `names` (any convention)."""
    where = {to_camel(str(n)): i for i, n in enumerate(names)}
    found = [(where[a], where[b]) for a, b in ((to_camel(a), to_camel(b)) for a, b in pairs) if {a, b} <= set(where)]
    return np.array(found, dtype=np.int64).reshape(-1, 2)


def _same_active_set(H: np.ndarray, g: np.ndarray, previous: np.ndarray) -> np.ndarray | None:
    """The minimiser of 1/2 w'Hw - g'w over [0, 1] with the weights at 0 and at 1 in `previous` held there, if
    it satisfies the KKT conditions (free weights inside [0, 1], each held one's gradient pointing out of the
    box), which for a strictly convex quadratic make it the unique solution; else None."""
    low, high = previous <= 0.0, previous >= 1.0
    free = ~(low | high)
    w = np.where(high, 1.0, 0.0)
    if free.any():
        try:
            w[free] = np.linalg.solve(H[np.ix_(free, free)], g[free] - H[np.ix_(free, high)].sum(axis=1))
        except np.linalg.LinAlgError:
            return None
        if (w[free] < 0).any() or (w[free] > 1).any():
            return None
    grad = H @ w - g
    return w if (grad[low] >= 0).all() and (grad[high] <= 0).all() else None


class BlendfitRegressor(RegressorMixin, BaseEstimator):
    """Bounded per-frame blendshape solve through a linear forward model (see the module docstring).

    Parameters
    ----------
    source : "labels" (the forward model fitted on the labelled poses by ridge) or "rig" (given to `fit` as
        `forward=(neutral, D)`, from the rig: the labels are not used).
    alphas : ridge strengths tried for the labels' forward model, chosen by leave-one-out (mm^2).
    l1, l2, temporal, symmetry, exclusion : the weights of the terms of E (>= 0).
    exclusive : pairs of shape names that should not be active together (names not in the region are skipped).
    solve : "frame" or "take" (`predict_sequence`). roughness : the second-difference weight of solve="take".
    shape_names : the region's shape names, in output order (symmetry and exclusive pairs are found by name).

    Learned: neutral_ (p,), D_ (p, k) in mm, scale_ (s), alpha_ and loo_mse_ (None / [] for source="rig"),
    symmetry_pairs_, exclusive_pairs_ ((q, 2) index arrays), n_features_in_, y_ndim_.
    """

    _parameter_checks = params.BLENDFIT  # each parameter's type, range or choices, declared once

    def __init__(
        self,
        source: str = "labels",
        alphas: tuple = (1e-3, 1e-2, 1e-1, 1.0, 10.0),
        l1: float = 0.5,
        l2: float = 0.5,
        temporal: float = 0.3,
        symmetry: float = 100.0,
        exclusion: float = 0.25,
        exclusive: tuple = (),
        solve: str = "frame",
        roughness: float = 0.0,
        shape_names: tuple | None = None,
    ) -> None:
        self.source = source
        self.alphas = alphas
        self.l1 = l1
        self.l2 = l2
        self.temporal = temporal
        self.symmetry = symmetry
        self.exclusion = exclusion
        self.exclusive = exclusive
        self.solve = solve
        self.roughness = roughness
        self.shape_names = shape_names

    # ------------------------------------------------------------------ fitting
    def fit(self, X, y, forward: tuple[np.ndarray, np.ndarray] | None = None) -> BlendfitRegressor:
        self._check_params()
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        Y = y.reshape(len(y), -1)
        if self.source == "rig":
            self.neutral_, self.D_ = self._rig(X, Y.shape[1], forward)
            self.alpha_, self.loo_mse_ = None, []
        else:
            self.neutral_, self.D_, self.alpha_, self.loo_mse_ = fit_forward(X, Y, self.alphas)
        self.scale_ = float(max(np.mean(np.sum(self.D_**2, axis=0)), 1e-12))
        names = self.shape_names if self.shape_names is not None else [f"s{i}" for i in range(Y.shape[1])]
        if len(names) != Y.shape[1]:
            raise RetargetError("model.shape_names", f"{len(names)} names for {Y.shape[1]} outputs")
        self.symmetry_pairs_ = symmetry_pairs(names)
        self.exclusive_pairs_ = named_pairs(names, self.exclusive)
        self.y_ndim_ = y.ndim
        self._factor(with_temporal=False)  # a non-convex setting is an error at fit, not at the first take
        return self

    def _rig(self, X: np.ndarray, k: int, forward) -> tuple[np.ndarray, np.ndarray]:
        """The rig's (neutral, D), the neutral moved to the frames' mean off the span of D: the actor's other
        identity where no expression can explain it (the labels are not read)."""
        if forward is None:
            raise RetargetError("model.source", "rig needs a session built from a rig (data=rig)")
        neutral, D = (np.asarray(a, dtype=float) for a in forward)
        if neutral.shape != (X.shape[1],) or D.shape != (X.shape[1], k):
            raise RetargetError("model.source", f"the rig gives D {D.shape}, the region needs {(X.shape[1], k)}")
        U, sv, _ = np.linalg.svd(D, full_matrices=False)
        U = U[:, sv > 1e-9 * max(sv.max(initial=0.0), 1e-300)]
        offset = X.mean(axis=0) - neutral
        return neutral + offset - U @ (U.T @ offset), D

    def _check_params(self) -> None:
        check_params(self)  # each value against its one declaration (models.params.BLENDFIT)

    # ------------------------------------------------------------------ the quadratic
    def _hessian(self, with_temporal: bool) -> np.ndarray:
        k = self.D_.shape[1]
        H = self.D_.T @ self.D_ / self.scale_ + (self.l2 + (self.temporal if with_temporal else 0.0)) * np.eye(k)
        for a, b in self.symmetry_pairs_:
            H[a, a] += self.symmetry
            H[b, b] += self.symmetry
            H[a, b] -= self.symmetry
            H[b, a] -= self.symmetry
        H *= 2.0
        for a, b in self.exclusive_pairs_:  # exclusion w_a w_b: off-diagonal only
            H[a, b] += self.exclusion
            H[b, a] += self.exclusion
        return H

    def _factor(self, with_temporal: bool):
        try:
            return cho_factor(self._hessian(with_temporal), lower=True)
        except np.linalg.LinAlgError:
            raise RetargetError(
                "model.exclusion", f"{self.exclusion} makes the solve non-convex; use a value below model.l2"
            ) from None

    def _linear(self, X: np.ndarray) -> np.ndarray:
        """(n, k) linear part g of every frame without the temporal pull."""
        return 2.0 * (X - self.neutral_) @ self.D_ / self.scale_ - self.l1

    def _box(self, factor, G: np.ndarray) -> np.ndarray:
        """Each row of G solved in [0, 1]: the batched unconstrained solution where it is feasible, else bvls."""
        W = cho_solve(factor, G.T).T
        bad = np.flatnonzero(((W < 0) | (W > 1)).any(axis=1))
        if len(bad):
            L = np.tril(factor[0])
            rhs = solve_triangular(L, G[bad].T, lower=True).T
            for row, b in zip(bad, rhs):
                W[row] = lsq_linear(L.T, b, bounds=(0.0, 1.0), method="bvls").x
        return W

    # ------------------------------------------------------------------ prediction
    def _prepared(self, X) -> np.ndarray:
        check_is_fitted(self)
        return validate_data(self, X, reset=False, dtype=np.float64)

    def _out(self, W: np.ndarray) -> np.ndarray:
        return W.ravel() if self.y_ndim_ == 1 else W

    def predict(self, X) -> np.ndarray:
        """Every frame solved on its own (no temporal term)."""
        X = self._prepared(X)
        return self._out(self._box(self._factor(False), self._linear(X)))

    def predict_sequence(self, X) -> np.ndarray:
        """Consecutive frames of a take, the temporal term across them (`solve`: frame by frame, or the take)."""
        X = self._prepared(X)
        G = self._linear(X)
        if len(X) == 0:
            return self._out(G)
        first = self._box(self._factor(False), G[:1])
        if self.solve == "take":
            return self._out(self._take(G, np.clip(self._box(self._factor(False), G), 0, 1)))
        if self.temporal == 0:
            return self._out(self._box(self._factor(False), G))
        factor, W, H = self._factor(True), np.empty_like(G), self._hessian(True)
        W[0] = first[0]
        for t in range(1, len(G)):
            g = G[t] + 2.0 * self.temporal * W[t - 1]
            w = _same_active_set(H, g, W[t - 1])  # the previous frame's bounds, kept only if exactly optimal
            W[t] = w if w is not None else self._box(factor, g[None])[0]
        return self._out(W)

    def _take(self, G: np.ndarray, start: np.ndarray) -> np.ndarray:
        """The whole take at once: sum_t E_t without the pull, + temporal |dw|^2 + roughness |d2w|^2."""
        H = self._hessian(False)
        shape = G.shape

        def energy(z):
            W = z.reshape(shape)
            HW = W @ H
            d, d2 = np.diff(W, axis=0), np.diff(W, n=2, axis=0)
            grad = HW - G
            grad[:-1] -= 2 * self.temporal * d
            grad[1:] += 2 * self.temporal * d
            grad[2:] += 2 * self.roughness * d2
            grad[1:-1] -= 4 * self.roughness * d2
            grad[:-2] += 2 * self.roughness * d2
            value = 0.5 * np.sum(W * HW) - np.sum(G * W)
            value += self.temporal * np.sum(d**2) + self.roughness * np.sum(d2**2)
            return value, grad.ravel()

        n = start.size
        result = minimize(
            energy,
            start.ravel(),
            jac=True,
            method="L-BFGS-B",
            bounds=Bounds(np.zeros(n), np.ones(n)),
            options={"maxiter": 2000, "ftol": 1e-10, "gtol": 1e-6},  # 3e-5 from 1e-13 / 1e-9, 1.6x faster
        )
        return result.x.reshape(shape)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.regressor_tags.poor_score = True  # outputs live in [0, 1]: a standardised target is out of reach
        return tags
