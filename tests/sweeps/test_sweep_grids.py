"""Search grids from the data (issue 26, item 4): sweeps/ann_search.yaml's `network: ${ann_grid:}` is built by the
sweeper's resolver (hydra_plugins/retarget_lab_sweeper/_grid.py) from the session the sweep runs on, at sweep
start: the embedded session gives exactly the grid the sweep file used to paste (344 trials), other data its own."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from helpers import ROOT, run_cli
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from hydra_plugins.retarget_lab_sweeper._params import parse_search_space
from retarget_lab.cli.app import CONF_DIR
from retarget_lab.errors import RetargetError
from retarget_lab.experiments.search import ann_search_grid
from retarget_lab.io import save_session
from retarget_lab.reports.tables import storage_url
from retarget_lab.sweep.trial import open_storage

# The (region, topology) choice() sweeps/ann_search.yaml pasted before it built its grid (the embedded session's).
PASTED = (ROOT / "tests" / "fixtures" / "ann_search_embedded_grid.txt").read_text().strip()


@pytest.fixture(autouse=True)
def _sweeps_on_search_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RETARGET_LAB_ROOT", str(ROOT))


def sweeper(*overrides: str, name: str = "ann_search") -> dict:
    """hydra.sweeper of the composed sweep, resolved as Hydra resolves it when it instantiates the sweeper."""
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"+sweeps={name}", *overrides], return_hydra_config=True)
    return OmegaConf.to_container(cfg.hydra.sweeper, resolve=True)


def rig_data() -> dict:
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="config", overrides=["data=rig"]).data, resolve=True)


def choices(params: dict) -> tuple:
    """The `network` param's Optuna choices, as the sweeper stores them."""
    space = parse_search_space(params, [], OverridesParser.create())
    return space.params["network"].distribution.choices


def pairs(params: dict) -> list[dict]:
    return [{"region": p["region"], "hidden": list(p["hidden"])} for p in params["network"]]


@pytest.mark.parametrize("name", ["ann_search", "ann_search_tanh"])
def test_embedded_grid_is_the_pasted_one(name: str) -> None:
    """The same 86 pairs, the same Optuna choices (so a study stored before still resumes), 344 trials."""
    conf = sweeper(name=name)
    assert choices(conf["params"]) == choices({"network": PASTED})
    assert len(conf["params"]["network"]) == 86
    assert conf["n_trials"] == conf["n_jobs"] == 344


@pytest.mark.slow
def test_the_rig_gets_its_own_grid() -> None:
    from retarget_lab.cli.app import load_data

    rig = sweeper("data=rig")
    assert pairs(rig["params"]) == ann_search_grid(load_data(OmegaConf.create(rig_data())))
    assert rig["n_trials"] == rig["n_jobs"] == 4 * len(rig["params"]["network"]) != 344
    assert pairs(rig["params"]) != pairs(sweeper()["params"])


@pytest.mark.slow
def test_a_session_folder_and_fewer_poses_get_their_own_grid(embedded_session, tmp_path: Path) -> None:
    """Each from its own training rows: a folder like the embedded session, and 12 poses (smaller Huang starts)."""
    from retarget_lab.data.poses import select_poses

    folder = save_session(embedded_session, tmp_path / "session")
    own = sweeper("data=session", f"data.path={folder}")
    assert pairs(own["params"]) == ann_search_grid(embedded_session)

    few = sweeper("poses.n=12")
    assert pairs(few["params"]) == ann_search_grid(select_poses(embedded_session, n=12))
    assert len(few["params"]["network"]) < 86  # fewer training rows: smaller Huang starts


def test_one_region_and_bad_uses() -> None:
    from hydra_plugins.retarget_lab_sweeper._grid import ann_grid, ann_grid_trials

    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="config", return_hydra_config=True)
    everything = ann_grid(_root_=cfg)
    assert ann_grid("eyes", _root_=cfg) == [p["hidden"] for p in everything if p["region"] == "eyes"]
    with pytest.raises(RetargetError, match="no region 'mouth'"):
        ann_grid("mouth", _root_=cfg)
    for bad in (0, -2, 1.5, True, "4"):
        with pytest.raises(RetargetError, match="whole number"):
            ann_grid_trials(bad, _root_=cfg)
    with pytest.raises(RetargetError, match="`data` block"):
        ann_grid(_root_=OmegaConf.create({"model": {}}))


@pytest.mark.slow
@pytest.mark.parametrize("data", ["data=session data.path={missing}", "data=rig data.n_train=-3"])
def test_bad_data_is_one_line_before_anything_is_written(data: str, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    args = data.format(missing=tmp_path / "nowhere").split()
    result = run_cli("retarget-lab", "-m", "+sweeps=ann_search", *args, f"hydra.sweep.dir={out}")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in result.stderr, lines
    assert "RetargetError" not in lines[0] and not out.exists()


@pytest.mark.slow
def test_rig_sweep_searches_the_rig_grid(tmp_path: Path) -> None:
    """A real `+sweeps=ann_search data=rig` (2 trials, 3 epochs): its first line names the rig's grid, and the
    study's `network` param holds the rig's pairs."""
    out = tmp_path / "sweep"
    result = run_cli(
        "retarget-lab", "-m", "+sweeps=ann_search", "data=rig", "model.epochs=3", "hydra.sweeper.n_trials=2",
        f"hydra.sweep.dir={out}",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    expected = sweeper("data=rig")["params"]
    n = len(expected["network"])
    first = result.stderr.splitlines()[0]
    assert first.startswith(f"grid: {n} networks from the rig session: upper "), first
    study = optuna.load_study(study_name="ann_search", storage=open_storage(storage_url(out)))
    trials = study.get_trials()
    assert len(trials) == 2 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    assert trials[0].distributions["network"].choices == choices(expected)


@pytest.mark.parametrize(
    ("override", "note"),
    [
        ("network={region: upper, hidden: [5]}", " (the command line's network= replaces it)"),
        ("~hydra.sweeper.params.network", " (no hydra.sweeper.params entry reads it)"),
        ("model.epochs=3", ""),
    ],
)
def test_the_grid_line_says_when_the_grid_is_not_searched(override: str, note: str) -> None:
    from hydra_plugins.retarget_lab_sweeper._grid import _replaced

    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+sweeps=ann_search", override], return_hydra_config=True)
    assert _replaced(cfg) == note


def test_a_yaml_list_of_dicts_with_strings_is_a_choice() -> None:
    """What ${ann_grid:} returns (a list of dicts), written in a sweep file as a YAML list: used to be a traceback
    (Hydra's QuotedString inside the parsed dicts)."""
    for value in ([{"region": "upper", "hidden": [5]}, {"region": "eyes", "hidden": [10, 5]}], [{"k": "it's"}]):
        space = parse_search_space({"network": value}, [], OverridesParser.create())
        texts = space.params["network"].texts
        assert len(texts) == len(value) and space.params["network"].distribution.choices == texts
        assert OverridesParser.create().parse_override(f"x={texts[0]}").value() == value[0]


def test_a_resolver_failing_with_our_error_is_its_one_line() -> None:
    from retarget_lab.cli.overrides import hydra_error

    def fail() -> None:
        raise RetargetError("data.path", "/nowhere: session folder not found")

    OmegaConf.register_new_resolver("test_grids_fail", fail, replace=True)
    cfg = OmegaConf.create({"hydra": {"sweeper": {"params": {"network": "${test_grids_fail:}"}}}})
    with pytest.raises(Exception) as caught:
        OmegaConf.resolve(cfg)
    assert str(hydra_error(caught.value)) == "data.path: /nowhere: session folder not found"
