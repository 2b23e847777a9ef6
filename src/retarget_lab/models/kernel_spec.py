"""The `model.*` configs of the three models beyond the paper (krr, gp, rbfi): estimator and summary.

Their config keys are exactly their estimators' parameters (conf/model/krr.yaml, gp.yaml, rbfi.yaml), each
declared once (`models.params`, each estimator's `_parameter_checks`), so a saved model's get_params() is
checked by the same declaration as a config.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from retarget_lab.models import params
from retarget_lab.models.gp import GPRegressor
from retarget_lab.models.krr import KRRRegressor
from retarget_lab.models.rbfi import RBFIRegressor

KERNEL_MODELS: dict[str, type] = dict(
    zip(params.KERNEL_MODEL_NAMES, (KRRRegressor, GPRegressor, RBFIRegressor), strict=True)
)
MODEL_OF_CLASS = {cls.__name__: name for name, cls in KERNEL_MODELS.items()}


def kernel_model(spec: Mapping):
    """The estimator of a checked `model.*` config (keys other than its parameters are ignored: a sweep may
    carry another model's)."""
    cls = KERNEL_MODELS[spec["name"]]
    return cls(**{k: spec[k] for k in cls._get_param_names() if k in spec})


def kernel_summary(model, gain2: float) -> dict:
    """What each region's fit chose by its own criterion (leave-one-out or marginal likelihood), for
    metrics.json. Leave-one-out errors are in weight units (model units / gain2)."""
    if isinstance(model, GPRegressor):
        return {
            "length_scale": [float(v) for v in model.length_scale_],
            "signal_variance": model.signal_variance_,
            "noise_variance": model.noise_variance_,
            "log_marginal_likelihood": model.log_marginal_likelihood_,
            "selected_by": "marginal likelihood",
        }
    cv = np.asarray(model.cv_mse_, dtype=float)
    best = float(np.nanmin(cv)) / gain2 if np.isfinite(cv).any() else None
    if isinstance(model, KRRRegressor):
        chosen = {"alpha": model.alpha_, "length_scale": model.length_scale_, "gamma": model.gamma_}
    else:
        chosen = {"smoothing": model.smoothing_, "epsilon": model.epsilon_, "degree": int(model.degree_)}
    return chosen | {"loo_mse": best, "selected_by": "leave-one-out" if best is not None else "defaults (< 3 poses)"}
