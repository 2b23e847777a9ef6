"""One source for each default: the Hydra config and the Python API give the same experiment for the same words.

Every config group is composed with Hydra (`initialize_config_dir` on the packaged conf/) and the experiment
`run_experiment` would run from it (`plan_experiment`: the completed model and preprocess options, the objective
and region, every region's estimator and its parameters) is compared with the one the API plans for the same
words, e.g. `retarget-lab model=ann` against `run_experiment(session, model={"name": "ann"})`. The defaults that
still live in Python beside the YAML (the paper's ANN preset, the data factories' keywords, `select_poses`)
are pinned to it here.
"""

from __future__ import annotations

import inspect

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from retarget_lab import defaults as conf
from retarget_lab.cli.configs import CONF_DIR
from retarget_lab.data.embedded import make_session
from retarget_lab.data.poses import select_poses
from retarget_lab.data.rig_session import make_rig_session
from retarget_lab.experiments.run import plan_experiment, run_experiment
from retarget_lab.models.ann import PAPER_ANN
from retarget_lab.pipeline.retargeter import Retargeter


def _compose(*overrides: str) -> dict:
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


def _experiment(plan) -> dict:
    """What an experiment is made of, in comparable form."""
    rt = plan.retargeter
    return {
        "model": plan.model,
        "preprocess": plan.preprocess,
        "objective": plan.objective,
        "region": plan.region,
        "fit_regions": plan.fit_regions,
        "estimators": {r: (type(rt.estimator(r)).__name__, rt.estimator(r).get_params()) for r in rt.regions},
    }


def _app_plan(session, *overrides: str):
    """The experiment `retarget-lab OVERRIDES` runs (the app hands run_experiment these dictionaries)."""
    cfg = _compose(*overrides)
    return plan_experiment(session, cfg["model"], cfg["preprocess"], cfg["objective"], cfg["region"])


def _defaults(function) -> dict:
    return {k: p.default for k, p in inspect.signature(function).parameters.items() if p.default is not p.empty}


@pytest.mark.parametrize("group", ["model", "preprocess", "postprocess", "data"])
def test_the_reader_sees_what_hydra_composes(group) -> None:
    """retarget_lab.conf reads each group file as Hydra does (numbers, nulls, ${seed}), without Hydra."""
    for option in conf.group_options(group):
        composed = _compose(f"{group}={option}")[group]
        composed.pop("_target_", None)
        assert conf.group_defaults(group, option) == composed, option
    top = _compose()
    assert conf.top_defaults() == {
        k: v for k, v in top.items() if k not in ("model", "preprocess", "postprocess", "data")
    }


@pytest.mark.parametrize("name", conf.group_options("model"))
def test_a_model_name_is_the_same_experiment(embedded_session, name) -> None:
    """`retarget-lab model=NAME` and `run_experiment(session, model={"name": NAME})`: the same options and the
    same estimators (model=ann: the paper's 10-10 / 15-10 / 25 in both)."""
    app = _experiment(_app_plan(embedded_session, f"model={name}"))
    assert _experiment(plan_experiment(embedded_session, {"name": name})) == app
    if name == "ann":
        hidden = {r: params["hidden"] for r, (_, params) in app["estimators"].items()}
        assert hidden == {"upper": (10, 10), "eyes": (15, 10), "lower": (25,)}


@pytest.mark.parametrize(
    "overrides, model, preprocess, top",
    [
        (["model=ann", "model.epochs=30", "seed=3"], {"name": "ann", "epochs": 30, "seed": 3}, {}, {}),
        (["model=ann", "model.hidden=huang"], {"name": "ann", "hidden": "huang"}, {}, {}),
        (["model=ann", "preprocess.regions=false"], {"name": "ann"}, {"regions": False}, {}),
        (
            ["model=ann", "model.region_hidden={upper:[5],eyes:[6],lower:[7]}"],
            {"name": "ann", "region_hidden": {"upper": [5], "eyes": [6], "lower": [7]}},
            {},
            {},
        ),
        (
            ["model=rbfn", "model.kernel=gaussian", "objective=test"],
            {"name": "rbfn", "kernel": "gaussian"},
            {},
            {"objective": "test"},
        ),
        (
            ["model=krr", "region=eyes", "preprocess.pca_variance=0.9"],
            {"name": "krr"},
            {"pca_variance": 0.9},
            {"region": "eyes"},
        ),
        (["model=gp", "seed=2"], {"name": "gp", "seed": 2}, {}, {}),
        (["preprocess.scale=null", "preprocess.whiten=false"], {"name": "rbfn"}, {"scale": None, "whiten": False}, {}),
    ],
)
def test_the_same_words_are_the_same_experiment(embedded_session, overrides, model, preprocess, top) -> None:
    app = _experiment(_app_plan(embedded_session, *overrides))
    assert _experiment(plan_experiment(embedded_session, model, preprocess, **top)) == app


def test_the_default_run_is_the_apis_default() -> None:
    """`retarget-lab` with no override: the default model and preprocessing, and run_experiment's and
    Retargeter's keyword defaults."""
    cfg = _compose()
    assert cfg["model"]["name"] == conf.default_option("model") == "rbfn"
    assert cfg["preprocess"] == conf.group_defaults("preprocess")
    for function in (run_experiment, plan_experiment):
        defaults = _defaults(function)
        assert (defaults["objective"], defaults["region"]) == (cfg["objective"], cfg["region"])
        assert defaults["preprocess"] is None  # None: the preprocess config's defaults, as checked above
    retargeter = _defaults(Retargeter.__init__)
    assert retargeter == cfg["preprocess"]
    assert _defaults(select_poses) == cfg["poses"]


def test_the_paper_ann_preset_is_the_configs() -> None:
    """models.ann.PAPER_ANN (ANNRegressor.paper(), the population's NetSpec.paper, the searches) trains as
    conf/model/ann.yaml does."""
    ann = _compose("model=ann")["model"]
    assert {k: v for k, v in PAPER_ANN.items() if k != "hidden"} == {k: ann[k] for k in PAPER_ANN if k != "hidden"}


@pytest.mark.parametrize("option, factory", [("embedded", make_session), ("rig", make_rig_session)])
def test_a_data_config_is_its_factorys_defaults(option, factory) -> None:
    """`data=embedded` is `make_session()`, `data=rig` is `load_rig_session("ict", "alex_rom_3")`: every knob
    the YAML names has the factory's default."""
    data = _compose(f"data={option}")["data"]
    defaults = _defaults(factory)
    assert {k: v for k, v in data.items() if k in defaults} == {k: defaults[k] for k in data if k in defaults}
    assert set(data) - set(defaults) <= {"_target_", "rig", "curves"}
