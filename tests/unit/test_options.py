"""Typed options (experiments.options): every model.*, preprocess.* and top-level value is checked by type and
range before any work, in run_experiment (notebooks) as in the app; sizes that cost memory are bounded."""

from __future__ import annotations

import pytest

from retarget_lab.errors import RetargetError
from retarget_lab.experiments import options
from retarget_lab.experiments.run import run_experiment
from retarget_lab.models import ann, rbfn

ANN = {"name": "ann", "hidden": [3], "epochs": 2}
RBFN = {"name": "rbfn"}


@pytest.mark.parametrize(
    "model, preprocess, where, problem",
    [
        (RBFN, {"regions": "off"}, "preprocess.regions", "must be true or false, got 'off'"),
        (RBFN, {"whiten": "no"}, "preprocess.whiten", "must be true or false, got 'no'"),
        (RBFN, {"stabilise": 1}, "preprocess.stabilise", "must be true or false, got 1"),
        (RBFN | {"shape_search": "no"}, {}, "model.shape_search", "must be true or false, got 'no'"),
        (ANN | {"epochs": True}, {}, "model.epochs", "must be an integer >= 1, got True"),
        (ANN | {"epochs": 2.0}, {}, "model.epochs", "must be an integer >= 1, got 2.0"),
        (RBFN, {"pca_components": 2.7}, "preprocess.pca_components", "must be an integer >= 1, got 2.7"),
        (RBFN, {"pca_variance": "abc"}, "preprocess.pca_variance", "must be a number in (0, 1], got 'abc'"),
        (RBFN, {"pca_variance": float("nan")}, "preprocess.pca_variance", "must be a number in (0, 1], got nan"),
        (RBFN, {"refine_iterations": -1}, "preprocess.refine_iterations", "must be an integer in [0, 1000], got -1"),
        (RBFN, {"scale": [0, "x"]}, "preprocess.scale", "must be [low, high] with low < high, or null; got [0, 'x']"),
        (RBFN | {"shape_step": 0}, {}, "model.shape_step", "must be a number > 0, got 0"),
        (RBFN | {"epsilon": -1.0}, {}, "model.epsilon", "must be a number > 0, got -1.0"),
        (RBFN | {"select_on": "train"}, {}, "model.select_on", "unknown value 'train' (choose from val, test)"),
        (ANN | {"learning_rate": "abc"}, {}, "model.learning_rate", "must be a number > 0, got 'abc'"),
        (ANN | {"hidden": [10, "x"]}, {}, "model.hidden[1]", "must be an integer layer size in [1, 100000], got 'x'"),
        (ANN | {"hidden": [10, 2.5]}, {}, "model.hidden[1]", "must be an integer layer size in [1, 100000], got 2.5"),
        (ANN | {"hidden": "[10,10]"}, {}, "model.hidden", "must be 'huang' or a list of layer sizes, got '[10,10]'"),
        (ANN | {"seed": "abc"}, {}, "model.seed", "must be an integer >= 0, got 'abc'"),
        (ANN | {"init": "zeros"}, {}, "model.init", "unknown value 'zeros' (choose from pybrain, uniform, normal)"),
        (
            ANN | {"hidden": None, "region_hidden": {"upper": [0]}},
            {},
            "model.region_hidden.upper[0]",
            "must be an integer layer size in [1, 100000], got 0",
        ),
    ],
)
def test_every_option_is_typed(embedded_session, model, preprocess, where, problem) -> None:
    with pytest.raises(RetargetError) as err:
        run_experiment(embedded_session, model=model, preprocess=preprocess)
    assert (err.value.where, err.value.problem) == (where, problem)


def test_top_level_options_are_typed(embedded_session) -> None:
    with pytest.raises(RetargetError, match=r"^objective: unknown value 1"):
        run_experiment(embedded_session, model=RBFN, objective=1)
    with pytest.raises(RetargetError, match=r"^seed: must be an integer >= 0, got 'abc'$"):
        options.check_config({"seed": "abc", "model": RBFN, "preprocess": {}})


def test_the_shape_grid_is_bounded_before_any_work(embedded_session) -> None:
    """shape_step=1e-7 once tried to allocate ~205 GiB; now it is refused from the grid's size alone."""
    with pytest.raises(RetargetError) as err:
        run_experiment(embedded_session, model=RBFN | {"shape_step": 1e-7})
    assert err.value.where == "model.shape_step" and "4e+07 values" in err.value.problem


def test_the_grid_memory_estimate_uses_the_real_sizes(embedded_session, monkeypatch) -> None:
    # a few hundred values x 33 training frames: ~5 MB; a 1 MiB budget refuses it with the estimate in the message
    assert options.shape_grid_bytes(401, 33, 9, 10) == 8.0 * 401 * (2 * 33**2 + 9 * 33 + 42 * 10)
    monkeypatch.setenv("RETARGET_LAB_MAX_MEMORY_GB", str(1 / 1024))
    with pytest.raises(RetargetError, match=r"^model.shape_step: the shape search over \d+ values needs about"):
        run_experiment(embedded_session, model=RBFN)


def test_ann_layers_are_bounded_by_a_memory_estimate(embedded_session, monkeypatch) -> None:
    assert options.ann_bytes([4, 3, 2], 10) == 8.0 * (4 * (5 * 3 + 4 * 2) + 3 * 10 * 9)
    with pytest.raises(RetargetError, match=r"^model.hidden: layers \[50000, 50000\] need about 74.5 GiB"):
        run_experiment(embedded_session, model=ANN | {"hidden": [50000, 50000]})
    # with the region's real input width and sample count (checked after encoding, before training)
    monkeypatch.setenv("RETARGET_LAB_MAX_MEMORY_GB", str(2 / 1024))
    with pytest.raises(RetargetError, match=r"^model.region_hidden.upper: layers \[2000\] need about"):
        run_experiment(embedded_session, model=ANN | {"hidden": None, "region_hidden": {"upper": [2000]}})
    monkeypatch.setenv("RETARGET_LAB_MAX_MEMORY_GB", "lots")
    with pytest.raises(RetargetError, match=r"^RETARGET_LAB_MAX_MEMORY_GB: must be a number of GiB"):
        run_experiment(embedded_session, model=ANN | {"hidden": [5]})


def test_valid_values_pass_and_are_normalised() -> None:
    spec = options.check_model({"name": "ann", "hidden": [10, 10], "learning_rate": 1, "epochs": 5})
    assert spec["hidden"] == (10, 10) and spec["learning_rate"] == 1.0 and isinstance(spec["learning_rate"], float)
    assert options.check_preprocess({"scale": [-1, 1], "pca_variance": None})["scale"] == (-1.0, 1.0)


def test_the_declared_choices_are_the_models() -> None:
    """options.py repeats the models' names so that the app checks them without importing torch."""
    assert options.ACTIVATIONS == tuple(ann.ACTIVATIONS)
    assert options.OPTIMIZERS == tuple(ann.OPTIMIZERS)
    assert options.INITS == tuple(ann.INITS) and options.REDUCTIONS == tuple(ann.REDUCTIONS)
    assert options.TRAINERS == tuple(ann.TRAINERS)
    assert options.KERNEL_NAMES == tuple(rbfn.KERNELS)
