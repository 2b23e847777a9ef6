"""Every estimator's parameters, each declared once: its type, range or choices (`retarget_lab.checks`).

scikit-learn's `_parameter_constraints` style with the project's own checks: each estimator's
`_parameter_checks` is its table here, `check_params` (`retarget_lab.checks.check_params`) validates an instance
against it, and `experiments/options.py` builds the `model.*` options from the same tables, so a choice list or
a range is written nowhere else. This module imports no estimator library (torch, scikit-learn): the app checks
a config with it before it loads them.

A model's config may carry options beyond its estimator's parameters: the RBFN's shape search (`RBFN_SEARCH`),
the ANN's per-region topologies (`ANN_CONFIG`). They are declared here too, beside the parameters they complete.
"""

from __future__ import annotations

from typing import Any

from retarget_lab.checks import (
    Check,
    boolean,
    choice,
    device,
    hidden_layers,
    integer,
    name_pairs,
    network_layers,
    nullable,
    number,
    number_list,
    positive_range,
    region_hidden,
    seed,
)
from retarget_lab.models.rbf_kernels import KERNELS, RBFI_KERNELS


def checked_in_fit(where: str, value: Any) -> Any:
    """A parameter checked against the data's shape in `fit` (an ANN's initial weights, its sample orders)."""
    return value


# ANNRegressor (models/ann.py): the training choices, each the one list of its names
ACTIVATIONS = ("sigmoid", "tanh")
OPTIMIZERS = ("sgd", "adam")
REDUCTIONS = ("sum", "mean")
INITS = ("pybrain", "uniform", "normal")  # "normal" is the old name of "pybrain": the same draws
TRAINERS = ("online", "batch")

RBFN: dict[str, Check] = {
    "kernel": choice(tuple(KERNELS), "kernel"),
    "epsilon": nullable(number(gt=0)),
    "smooth": number(),
}
RBFN_SEARCH: dict[str, Check] = {  # models/rbfn.py shape_grid and select_shape, the section 5.2 search
    "shape_search": boolean,
    "shape_width": number(gt=0),
    "shape_step": number(gt=0),
    "select_on": choice(("val", "test")),
}
ANN: dict[str, Check] = {
    "hidden": network_layers,
    "activation": choice(ACTIVATIONS),
    "optimizer": choice(OPTIMIZERS),
    "learning_rate": number(gt=0),
    "epochs": integer(1),
    "loss_reduction": choice(REDUCTIONS),
    "init": choice(INITS),
    "trainer": choice(TRAINERS),
    "seed": seed,
    "device": device,
    "initial_weights": checked_in_fit,
    "sample_orders": checked_in_fit,
}
ANN_CONFIG: dict[str, Check] = {  # the config's topology: one for every region (null: region_hidden), or per region
    "hidden": nullable(hidden_layers),  # the config's: at least one hidden layer (the estimator's may be none)
    "region_hidden": nullable(region_hidden),
}
KRR: dict[str, Check] = {"alphas": number_list(gt=0), "length_scales": number_list(gt=0)}
GP: dict[str, Check] = {
    "ard": boolean,
    "n_restarts": integer(0, 100),
    "length_scale_bounds": positive_range,
    "noise_bounds": positive_range,
    "seed": seed,
}
RBFI: dict[str, Check] = {
    "kernel": choice(tuple(RBFI_KERNELS), "kernel"),
    "degree": nullable(integer(-1, 5)),
    "smoothings": number_list(ge=0),
    "epsilons": number_list(gt=0),
}

# Every model's estimator parameters by the model's config name (conf/model/<name>.yaml); KERNEL_MODEL_NAMES are
# the models beyond the paper, built by models/kernel_spec.py from their config alone.
# BlendfitRegressor (pipeline/blendfit.py): the forward model's source and the solve's terms (docs/beyond_paper.md).
BLENDFIT_SOURCES = ("labels", "rig")
BLENDFIT_SOLVES = ("frame", "take")
BLENDFIT: dict[str, Check] = {
    "source": choice(BLENDFIT_SOURCES, "source"),
    "alphas": number_list(gt=0),
    "l1": number(ge=0),
    "l2": number(ge=0),
    "temporal": number(ge=0),
    "symmetry": number(ge=0),
    "exclusion": number(ge=0),
    "exclusive": name_pairs,
    "solve": choice(BLENDFIT_SOLVES, "solve"),
    "roughness": number(ge=0),
    "shape_names": checked_in_fit,  # set per region by the pipeline, checked against the outputs in fit
}

ESTIMATORS: dict[str, dict[str, Check]] = {
    "rbfn": RBFN,
    "ann": ANN,
    "krr": KRR,
    "gp": GP,
    "rbfi": RBFI,
    "blendfit": BLENDFIT,
}
KERNEL_MODEL_NAMES = ("krr", "gp", "rbfi")
