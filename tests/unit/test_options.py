"""Typed options (experiments.options): every model.*, preprocess.* and top-level value is checked by type and
range before any work, in run_experiment (notebooks) as in the app; sizes that cost memory are bounded."""

from __future__ import annotations

import pytest

from retarget_lab import checks
from retarget_lab.errors import RetargetError
from retarget_lab.experiments import options
from retarget_lab.experiments.run import run_experiment
from retarget_lab.models import ann, params, rbfn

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
        (ANN | {"epochs": 2.0}, {}, "model.epochs", "must be an integer >= 1, got 2.0 (write 2)"),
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
        (ANN | {"seed": "abc"}, {}, "model.seed", "must be an integer seed in [0, 4294967295], got 'abc'"),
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
    with pytest.raises(RetargetError, match=r"^seed: must be an integer seed in \[0, 4294967295\], got 'abc'$"):
        options.check_config({"seed": "abc", "model": RBFN, "preprocess": {}})


def test_the_shape_grid_is_bounded_before_any_work(embedded_session) -> None:
    """shape_step=1e-7 once tried to allocate ~205 GiB; now it is refused from the grid's size alone."""
    with pytest.raises(RetargetError) as err:
        run_experiment(embedded_session, model=RBFN | {"shape_step": 1e-7})
    assert err.value.where == "model.shape_step" and "4e+07 values" in err.value.problem


def test_the_grid_memory_estimate_uses_the_real_sizes(embedded_session, monkeypatch) -> None:
    # a few hundred values x 33 training frames: ~5 MB; a 1 MiB budget refuses it with the estimate in the message
    assert checks.shape_grid_bytes(401, 33, 9, 10) == 8.0 * 401 * (2 * 33**2 + 9 * 33 + 42 * 10)
    monkeypatch.setenv("RETARGET_LAB_MAX_MEMORY_GB", str(1 / 1024))
    with pytest.raises(RetargetError, match=r"^model.shape_step: the shape search over \d+ values needs about"):
        run_experiment(embedded_session, model=RBFN)


def test_ann_layers_are_bounded_by_a_memory_estimate(embedded_session, monkeypatch) -> None:
    assert checks.ann_bytes([4, 3, 2], 10) == 8.0 * (4 * (5 * 3 + 4 * 2) + 3 * 10 * 9)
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


def test_the_models_maps_cover_the_declared_choices() -> None:
    """ann.py maps the declared names (models.params) to torch's functions; rbfn's kernels are the declaration."""
    assert tuple(ann.ACTIVATIONS) == params.ACTIVATIONS and tuple(ann.OPTIMIZERS) == params.OPTIMIZERS
    assert options.SCHEMAS["rbfn"]["kernel"].choices == tuple(rbfn.KERNELS)


# ---------------------------------------------------------------------------------------------- issue 25, item 6
@pytest.mark.parametrize("value", [-1, 2**32, 10**24, 1.5, 1e3, "7", True, None])
@pytest.mark.parametrize("where", ["seed", "model.seed", "poses.seed"])
def test_every_seed_is_bounded_to_numpys_range(where: str, value) -> None:
    """numpy's RandomState refuses a seed < 0 or >= 2**32 (a traceback deep in the ANN or a sampler)."""
    model = {"name": "ann", "hidden": [3]} | ({"seed": value} if where == "model.seed" else {})
    config = {"model": model, "preprocess": {}} | ({"seed": value} if where == "seed" else {})
    if where == "poses.seed":
        config["poses"] = {"n": None, "selection": "random", "seed": value}
    with pytest.raises(RetargetError) as err:
        options.check_config(config)
    assert err.value.where == where and err.value.problem.startswith("must be an integer seed in [0, 4294967295]")
    assert options.seed(where, 2**32 - 1) == 2**32 - 1 and options.seed(where, 0) == 0


def test_whole_numbers_written_as_floats_are_refused_with_the_spelling() -> None:
    with pytest.raises(RetargetError, match=r"^model.epochs: must be an integer >= 1, got 1000.0 \(write 1000\)$"):
        options.check_model({"name": "ann", "epochs": 1e3})
    with pytest.raises(RetargetError, match=r"got 2.5$"):  # a real fraction: no hint
        options.check_model({"name": "ann", "epochs": 2.5})


@pytest.mark.parametrize("trainer", ["online", "batch"])
def test_epochs_are_bounded_by_the_memory_of_their_orders_and_curves(trainer: str) -> None:
    """model.epochs=1e12 once tried a 240 TiB (epochs, n) float64 array of sample orders."""
    assert checks.epoch_bytes(1000, 33, 3) == 8.0 * 1000 * (66 + 3)
    with pytest.raises(RetargetError, match=r"^model.epochs: 1000000000000 epochs need about [\d.e+]+ GiB"):
        options.check_model({"name": "ann", "epochs": 10**12, "trainer": trainer})
    options.check_model({"name": "ann", "epochs": 5000, "trainer": trainer})  # the paper's sweeps


def test_epochs_are_bounded_with_the_real_sample_count(embedded_session, monkeypatch) -> None:
    # 20000 epochs x 33 rows: ~10 MiB of orders, within 8 GiB but not within 1 MiB
    monkeypatch.setenv("RETARGET_LAB_MAX_MEMORY_GB", str(1 / 1024))
    with pytest.raises(RetargetError, match=r"^model.epochs: 20000 epochs need about"):
        run_experiment(embedded_session, model=ANN | {"epochs": 20000, "trainer": "online"})


def test_the_population_trainer_bounds_its_epochs(monkeypatch) -> None:
    import numpy as np

    from retarget_lab.models.population import NetSpec, train_population

    monkeypatch.setenv("RETARGET_LAB_MAX_MEMORY_GB", str(1 / 1024))
    rng = np.random.default_rng(0)
    spec = NetSpec((3,), "sigmoid", "sgd", 0.01, "sum", "pybrain", 0, 100_000, "online")
    with pytest.raises(RetargetError, match=r"^model.epochs: 100000 epochs need about"):
        train_population([spec] * 3, rng.normal(size=(20, 4)), rng.normal(size=(20, 2)), epochs=100_000)


@pytest.mark.parametrize(
    "config, where, hint",
    [
        ({"model": {"name": "rbfn", "kernal": "linear"}}, "model.kernal", "did you mean model.kernel?"),
        ({"model": {"name": "ann", "epoch": 3}}, "model.epoch", "did you mean model.epochs?"),
        ({"model": RBFN, "preprocess": {"whitn": True}}, "preprocess.whitn", "did you mean preprocess.whiten?"),
        ({"model": RBFN, "sed": 1}, "sed", "did you mean seed?"),
        ({"model": RBFN, "trial": {"report_evry": 3}}, "trial.report_evry", "did you mean trial.report_every?"),
        ({"model": RBFN, "zzz": 1}, "zzz", "unknown option (known: poses, seed"),
    ],
)
def test_unknown_keys_are_refused_with_the_closest_known_one(config: dict, where: str, hint: str) -> None:
    with pytest.raises(RetargetError) as err:
        options.check_config(config)
    assert err.value.where == where and hint in err.value.problem


def test_keys_a_sweep_file_uses_are_known() -> None:
    """A helper key that an interpolation reads (sweeps/ann_search.yaml's `network`, ann_trainers' `pairing`)
    is used, not unknown; a key of another model is left alone (a sweep over `model` carries both)."""
    raw = {
        "network": {"region": "upper", "hidden": [5]},
        "region": "${network.region}",
        "model": {"hidden": "${network.hidden}"},
    }
    config = {
        "network": {"region": "upper", "hidden": [5]},
        "region": "upper",
        "model": {"name": "rbfn", "hidden": [5]},
    }
    options.check_config(config, raw)
    with pytest.raises(RetargetError, match=r"^network: unknown option"):
        options.check_config(config)
    assert options.interpolated_keys({"a": ["${b.c}", "${oc.env:X}", "x ${d[0]} ${.rel}"]}) == {"b", "d"}


def test_trial_options_are_typed() -> None:
    with pytest.raises(RetargetError, match=r"^trial.report_every: must be an integer >= 1, got 0$"):
        options.check_trial({"report_every": 0})
    with pytest.raises(RetargetError, match=r"^trial.workers: must be an integer in \[1, 1024\], got 1.5$"):
        options.check_trial({"workers": 1.5})
    options.check_trial({"storage": None, "study": None, "id": None, "batch": None, "report_every": 10, "workers": 2})


@pytest.mark.parametrize(
    "conf, where, problem",
    [
        ({"n_trials": "abc"}, "n_trials", "must be an integer in [1, 10000000], got 'abc'"),
        ({"n_trials": -1}, "n_trials", "must be an integer in [1, 10000000], got -1"),
        ({"n_jobs": 1.5}, "n_jobs", "must be an integer in [1, 10000], got 1.5"),
        ({"n_jobs": 0}, "n_jobs", "must be an integer in [1, 10000], got 0"),
        ({"population_size": True}, "population_size", "must be an integer in [1, 10000], got True"),
        ({"max_failure_rate": float("nan")}, "max_failure_rate", "must be a number in [0, 1], got nan"),
        ({"storage": 5}, "storage", "must be a non-empty string, got 5"),
        ({"population": "yes"}, "population", "must be true or false, got 'yes'"),
        ({"sampler": {"seed": 2**32}}, "sampler.seed", "must be an integer seed in [0, 4294967295], got 4294967296"),
        (
            {"sampler": {"_target_": "optuna.samplers.TPESampler", "seed": -1}},
            "sampler.seed",
            "must be an integer seed",
        ),
        ({"sampler": {"type": "tpee"}}, "sampler.type", "unknown sampler 'tpee' (choose from tpe, random, grid"),
        ({"pruner": {"reduction_factor": 1}}, "pruner.reduction_factor", "must be an integer in [2, 1000], got 1"),
        ({"pruner": {"max_resource": "many"}}, "pruner.max_resource", "must be an integer in [1, 10000000]"),
    ],
)
def test_the_sweepers_options_are_typed(conf: dict, where: str, problem: str) -> None:
    from dataclasses import asdict

    from hydra_plugins.retarget_lab_sweeper.config import RetargetOptunaSweeperConf

    options.check_sweeper(asdict(RetargetOptunaSweeperConf()))  # the defaults pass
    with pytest.raises(RetargetError) as err:
        options.check_sweeper(conf)
    assert err.value.where == f"hydra.sweeper.{where}" and err.value.problem.startswith(problem)


def test_the_declared_sweeper_choices_are_the_sweepers() -> None:
    from hydra_plugins.retarget_lab_sweeper._study import SAMPLERS
    from retarget_lab.sweep.console import MODES
    from retarget_lab.sweep.trial import PRUNERS

    assert options.SAMPLER_TYPES == tuple(SAMPLERS) and options.CONSOLE_MODES == tuple(MODES)
    assert set(options.PRUNER_TYPES) == set(PRUNERS)
