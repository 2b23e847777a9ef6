"""The `preprocess.*` options (conf/preprocess/paper.yaml), each declared once: the pipeline's counterpart of
`models/params.py`. The run config (`experiments/options.py`) and a saved model (`io/model_files.py`) are
checked against them; this module imports no scikit-learn, so the app checks a config without it.
"""

from __future__ import annotations

from collections.abc import Mapping

from retarget_lab.checks import Check, apply, boolean, integer, nullable, number, scale_range, unknown_option

PREPROCESS: dict[str, Check] = {
    "stabilise": boolean,
    "refine_iterations": integer(0, 1000),
    "regions": boolean,
    "standardise": boolean,
    "pca_variance": nullable(number(gt=0, le=1)),
    "pca_components": nullable(integer(1)),
    "whiten": boolean,
    "scale": nullable(scale_range),
}


def check_preprocess(options: Mapping) -> dict:
    """The `preprocess.*` options, type- and range-checked; an unknown key is an error."""
    unknown_option("preprocess.", options, PREPROCESS)
    return apply(PREPROCESS, options, "preprocess.")
