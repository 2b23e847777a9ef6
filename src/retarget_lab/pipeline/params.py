"""The `preprocess.*` options (conf/preprocess/paper.yaml) and the `postprocess.*` ones (conf/postprocess/),
each declared once: the pipeline's counterpart of
`models/params.py`. The run config (`experiments/options.py`) and a saved model (`io/model_files.py`) are
checked against them; this module imports no scikit-learn, so the app checks a config without it.
"""

from __future__ import annotations

from collections.abc import Mapping

from retarget_lab.checks import (
    Check,
    apply,
    boolean,
    choice,
    integer,
    nullable,
    number,
    scale_range,
    shown,
    unknown_option,
)
from retarget_lab.defaults import group_defaults
from retarget_lab.errors import RetargetError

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


# postprocess.* (retarget_lab.pipeline.postprocess): the keys of each, as conf/postprocess/<name>.yaml holds them.
MAX_FILTER_WINDOW = 10_001  # frames of a Savitzky-Golay window: more than a minute at 120 Hz is a typo
MAX_FILTER_ORDER = 10  # a local polynomial of higher degree is numerically unstable and no smoother
POSTPROCESS: dict[str, dict[str, Check]] = {
    "none": {},
    "clip": {},
    "savgol": {"window": integer(3, MAX_FILTER_WINDOW), "order": integer(0, MAX_FILTER_ORDER)},
    "one_euro": {"min_cutoff": number(gt=0), "beta": number(ge=0), "d_cutoff": number(gt=0)},
}


def check_postprocess(options: Mapping) -> dict:
    """The `postprocess.*` options: a known name, only that filter's keys, each typed and bounded; a
    Savitzky-Golay window odd and greater than its order."""
    if not isinstance(options, Mapping):
        raise RetargetError("postprocess", f"must be a mapping with a name, got {shown(options)}")
    name = choice(tuple(POSTPROCESS), "postprocess")("postprocess.name", options.get("name"))
    unknown_option("postprocess.", options, ["name", *POSTPROCESS[name]])
    out = apply(POSTPROCESS[name], options, "postprocess.")
    if name == "savgol" and "window" in out:
        if out["window"] % 2 == 0:
            raise RetargetError("postprocess.window", f"must be an odd number of frames, got {out['window']}")
        if "order" in out and out["order"] >= out["window"]:
            raise RetargetError(
                "postprocess.order", f"must be less than postprocess.window ({out['window']}), got {out['order']}"
            )
    return out


def postprocess_options(options: Mapping | None) -> dict:
    """The `postprocess.*` options with the keys left out taken from conf/postprocess/<name>.yaml (None or {}:
    the default, none), checked."""
    if options is not None and not isinstance(options, Mapping):
        check_postprocess(options)  # the one-line error
    options = dict(options or {})
    if options.get("name", "none") not in POSTPROCESS:
        check_postprocess(options)  # the one-line error naming the choices
    return check_postprocess(group_defaults("postprocess", options.get("name", "none")) | options)
