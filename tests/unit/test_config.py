"""Compose `conf/` with real overrides, then run the composed experiment through the plain-Python core."""

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from retarget_lab.cli.app import CONF_DIR, load_data
from retarget_lab.experiments.run import run_experiment


def _compose(*overrides):
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def test_defaults_are_the_paper():
    cfg = _compose()
    assert cfg.model.name == "rbfn" and cfg.model.kernel == "multiquadric"
    assert cfg.preprocess.pca_variance == 0.85 and cfg.preprocess.whiten and list(cfg.preprocess.scale) == [0, 1]
    assert cfg.preprocess.regions


def test_ann_overrides_compose():
    cfg = _compose("model=ann", "model.hidden=[10,10]", "seed=3")
    assert cfg.model.name == "ann" and list(cfg.model.hidden) == [10, 10] and cfg.model.seed == 3
    assert _compose("model=ann", "model.hidden=huang").model.hidden == "huang"
    assert dict(_compose("model=ann").model.region_hidden) == {
        "upper": [10, 10],
        "eyes": [15, 10],
        "lower": [25],
    }


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [
        ["model=rbfn"],
        ["model=rbfn", "preprocess.regions=false"],
        ["model=rbfn", "preprocess.scale=[-1,1]"],
        ["model=rbfn", "preprocess.scale=null", "preprocess.whiten=false"],
        ["model=rbfn", "model.kernel=linear"],
        ["model=rbfn", "preprocess.pca_components=3", "preprocess.stabilise=false"],
        ["model=ann", "model.epochs=30"],
        [
            "model=ann",
            "model.epochs=30",
            "preprocess.regions=false",
            "model.activation=tanh",
            "preprocess.scale=[-1,1]",
        ],
        ["model=ann", "model.epochs=30", "model.region_hidden={upper:[10,10],eyes:[15,10],lower:[25]}"],
        ["model=ann", "model.epochs=30", "preprocess.scale=null", "model.trainer=batch", "model.optimizer=adam"],
        ["model=ann", "model.epochs=30", "region=eyes"],
    ],
)
def test_composed_configs_run(embedded_session, overrides):
    cfg = _compose(*overrides)
    session = embedded_session
    result = run_experiment(
        session,
        model=OmegaConf.to_container(cfg.model, resolve=True),
        preprocess=OmegaConf.to_container(cfg.preprocess, resolve=True),
        objective=cfg.objective,
        region=cfg.region,
    )
    m = result.metrics
    regions = [cfg.region] if cfg.region else (["upper", "eyes", "lower"] if cfg.preprocess.regions else ["face"])
    assert m["regions"] == regions
    for split in ("train", "val", "test"):
        assert all(v == v for v in m["mse"][split].values())  # no NaN
    if cfg.model.name == "ann":
        assert set(result.curves["region"]) == set(regions)
    if cfg.model.name == "ann" and cfg.model.hidden is None and cfg.preprocess.regions and not cfg.region:
        assert m["ann"]["eyes"]["hidden_layers"] == [15, 10] and m["ann"]["lower"]["hidden_layers"] == [25]


def test_data_factory_is_plain_python():
    cfg = _compose("data.seed=4")
    session = load_data(cfg.data)
    assert session.meta.get("seed", 4) == 4
