"""Issue 30, item 4: one declaration per option. Each estimator declares its parameters once
(models/params.py, the estimator's `_parameter_checks`); the `model.*` options are those declarations; no
choice list is written twice; the reproduction's presets are the experiment defaults (conf/)."""

from __future__ import annotations

import ast
import shutil
from importlib import resources
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
import yaml

from retarget_lab import defaults
from retarget_lab.experiments import options
from retarget_lab.models import KERNELS, ANNRegressor, GPRegressor, KRRRegressor, RBFIRegressor, RBFNRegressor, params
from retarget_lab.models.online import ACTIVATION_CODES
from retarget_lab.models.population.backend import NumpyBackend, TorchBackend

SRC = Path(__file__).resolve().parents[2] / "src"
ESTIMATORS = {"rbfn": RBFNRegressor, "ann": ANNRegressor, "krr": KRRRegressor, "gp": GPRegressor, "rbfi": RBFIRegressor}
CONFIG_ONLY = {"rbfn": params.RBFN_SEARCH, "ann": params.ANN_CONFIG}
SPLIT_NAMES = {"val", "test"}  # model.select_on's choices are split names, which the code names as such everywhere


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_each_estimator_declares_each_of_its_parameters(name: str) -> None:
    cls = ESTIMATORS[name]
    assert cls._parameter_checks is params.ESTIMATORS[name]
    assert set(cls._parameter_checks) == set(cls().get_params())


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_each_model_option_is_its_one_declaration(name: str) -> None:
    """Every `model.*` key of a model is checked by the very object its estimator (or its config table)
    declares; only the ANN's `hidden` is declared in both, the config's being the estimator's made nullable."""
    estimator, config = params.ESTIMATORS[name], CONFIG_ONLY.get(name, {})
    assert set(estimator) & set(config) == ({"hidden"} if name == "ann" else set())
    for key, check in options.SCHEMAS[name].items():
        declared = config.get(key, estimator.get(key))
        assert check is declared, f"model.{key} of {name} is not its declaration"
    assert options.MODEL_NAMES == tuple(params.ESTIMATORS)


def _literal_string_lists() -> list[tuple[frozenset, str]]:
    """Every tuple, list or set literal of two or more strings in the package and the sweeper plugin."""
    found = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)) and len(node.elts) >= 2:
                if all(isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts):
                    found.append((frozenset(e.value for e in node.elts), f"{path.relative_to(SRC)}:{node.lineno}"))
    return found


def test_no_choice_list_of_a_model_option_is_written_twice() -> None:
    """The choices of every `model.*` option (and the model names) appear as a literal list at most once in the
    source: the other places derive them (from the declaration, or from the kernel tables they name)."""
    choices = {
        f"model.{key}": frozenset(check.choices)
        for schema in (options.COMMON_MODEL, *options.SCHEMAS.values())
        for key, check in schema.items()
        # blendfit's solve (frame | take) has the names of the labels' key columns, which are not its choices
        if hasattr(check, "choices") and set(check.choices) not in (SPLIT_NAMES, {"frame", "take"})
    }
    assert {"model.name", "model.kernel", "model.activation", "model.trainer", "model.init"} <= set(choices)
    literals = _literal_string_lists()
    for option, names in choices.items():
        places = [where for found, where in literals if found == names]
        assert len(places) <= 1, f"{option}'s choices are written in {places}"


def test_the_implementations_name_exactly_the_declared_activations() -> None:
    """Maps from a declared name to its implementation (torch's, the numba kernels', the population backends')
    cover the declared choices, no more and no fewer."""
    for table in (ACTIVATION_CODES, NumpyBackend().act, TorchBackend.act):
        assert set(table) == set(params.ACTIVATIONS)
    from retarget_lab.models import ann

    assert tuple(ann.ACTIVATIONS) == params.ACTIVATIONS and tuple(ann.OPTIMIZERS) == params.OPTIMIZERS


def test_the_reports_presets_follow_the_conf_defaults(tmp_path: Path, monkeypatch) -> None:
    """A modified copy of the packaged conf/: the reproduction's presets (final topologies, epochs, shape
    step, PCA variance) are its values, not numbers typed again in reproduction/runs.py."""
    from retarget_lab.reproduction import claims, runs

    conf = tmp_path / "conf"
    shutil.copytree(Path(str(resources.files(defaults.CONF_PACKAGE))), conf)
    edits = {
        "model/ann.yaml": {"epochs": 1234, "region_hidden": {"upper": [7], "eyes": [6, 4], "lower": [9]}},
        "model/rbfn.yaml": {"shape_step": 0.05},
        "preprocess/paper.yaml": {"pca_variance": 0.9},
    }
    for name, changed in edits.items():
        values = yaml.safe_load((conf / name).read_text()) | changed
        (conf / name).write_text(yaml.safe_dump(values))

    def load(name: str) -> dict:
        return yaml.load((conf / name).read_text(), Loader=defaults._Loader) or {}  # noqa: S506 - a safe loader

    monkeypatch.setattr(defaults, "_load", load)
    for quick in (False, True):
        settings = runs.Settings.make(quick)
        assert settings.topologies == {"upper": (7,), "eyes": (6, 4), "lower": (9,)}
        assert settings.variance == 0.9 and (quick or settings.variances == (0.80, 0.85, 0.90, 0.95))
    full = runs.Settings.make(False)
    assert full.fit_epochs == 1234 and full.shape_step == 0.05
    assert runs.Settings.make(True).variances == (0.9,)

    rows = [  # a kernel study at two variances: the table is the preset's
        dict(seed=0, pca_variance=v, kernel=k, region=r, test_mse=v, val_mse=v)
        for v in (0.85, 0.9)
        for k in KERNELS
        for r in runs.REGIONS
    ]
    table = claims.kernel_table(SimpleNamespace(kernels=pd.DataFrame(rows)), 0, "test")
    assert (table["mean"] == 0.9).all()
