"""The retarget_optuna sweeper: grammar, the job-side reporter, and real sweeps of tests/sweeper_app."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from helpers import TESTS
from hydra.core.override_parser.overrides_parser import OverridesParser
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution
from optuna.trial import FrozenTrial, TrialState, create_trial

from hydra_plugins.retarget_lab_sweeper._params import hydra_text, parse_search_space
from retarget_lab.errors import RetargetError
from retarget_lab.sweep.ledger import surplus
from retarget_lab.sweep.trial import NullReporter, TrialReporter, open_reporter

APP = TESTS / "sweeper_app" / "app.py"
STUDY = "app"  # the default study name: ${hydra.job.name}

optuna.logging.set_verbosity(optuna.logging.WARNING)


def space(*arguments: str, params: dict | None = None):
    return parse_search_space(params or {}, list(arguments), OverridesParser.create())


# ---- grammar


def test_float_range_is_exact() -> None:
    param = space("x=range(0.8, 1.0, 0.05)").params["x"]
    assert param.points == (0.8, 0.85, 0.9, 0.95)
    assert isinstance(param.distribution, CategoricalDistribution)
    assert space("x=range(0, 1, 0.1)").params["x"].points == (
        0.0,
        0.1,
        0.2,
        0.3,
        0.4,
        0.5,
        0.6,
        0.7,
        0.8,
        0.9,
    )
    assert space("x=range(0.5, 0.2, -0.1)").params["x"].points == (0.5, 0.4, 0.3)
    assert param.to_override(0.85) == "x=0.85"


def test_int_range_choice_interval() -> None:
    s = space(
        "n=range(5, 30, 5)",
        "layers=choice([10,10],[15,10],[25])",
        "opt=adam,sgd",
        "lr=tag(log, interval(1e-4, 1e-1))",
        "units=tag(int, interval(1, 64))",
        "k=tag(log, range(1, 9))",
        "fixed=3",
    )
    n, layers, opt = s.params["n"], s.params["layers"], s.params["opt"]
    assert tuple(n.points) == (5, 10, 15, 20, 25) and n.distribution == IntDistribution(5, 25, step=5)
    assert layers.points == ("[10,10]", "[15,10]", "[25]")
    assert layers.to_override("[15,10]") == "layers=[15,10]"
    assert opt.to_override("sgd") == "opt='sgd'"
    assert s.params["lr"].distribution == FloatDistribution(1e-4, 1e-1, log=True) and s.params["lr"].points is None
    assert s.params["units"].distribution == IntDistribution(1, 64)
    assert s.params["k"].distribution == IntDistribution(1, 8, log=True)
    assert s.fixed == ("fixed=3",)
    assert len(space("a=1,2,3", "b=range(0.8,1.0,0.05)").grid()) == 12


def test_params_config_and_command_line() -> None:
    s = space("y=5,6", params={"x": [1, 2, "a"], "y": "choice(1, 2)"})
    assert s.params["x"].distribution == CategoricalDistribution([1, 2, "a"])
    assert s.params["x"].where == "hydra.sweeper.params.x"
    assert tuple(s.params["y"].points) == (5, 6)  # the command line wins


@pytest.mark.parametrize(
    "override",
    [
        "x=interval(0,",
        "x=rang(0, 1)",
        "x=range(0, 1, 0)",
        "x=range(3, 1)",
        "x=interval(2, 1)",
        "x=tag(lgo, interval(0, 1))",
        "x=tag(log, range(1, 10, 2))",
        "x=tag(log, range(0.1, 1, 0.1))",
    ],
)
def test_bad_grammar_is_one_line(override: str) -> None:
    with pytest.raises(RetargetError) as err:
        space(override)
    assert err.value.where == "x" and "\n" not in str(err.value)


@pytest.mark.parametrize("text", ["it's", "a\\", "C:\\dir\\", "x\\'y", "1", "b c", "pg://u:p@h/db?a=1&b=2", "${x}"])
def test_hydra_text_round_trips(text: str) -> None:
    parsed = OverridesParser.create().parse_override(f"k={hydra_text(text)}")
    assert parsed.value() == text or text == "${x}"  # an interpolation stays one


def test_surplus_keeps_the_earliest_place_holders() -> None:
    def trial(number: int, x: int, state: TrialState = TrialState.RUNNING, **attrs: str) -> FrozenTrial:
        frozen = create_trial(state=state, value=None if state != TrialState.COMPLETE else 1.0, user_attrs=attrs)
        frozen.number, frozen.params = number, {"x": x}
        return frozen

    # two sweeps asked for grid point 1 at once (#2, #3) and one trial too many (#5); #1 was discarded earlier
    trials = [
        trial(0, 0, TrialState.COMPLETE),
        trial(1, 1, TrialState.FAIL, discarded="interrupted"),
        trial(2, 1),
        trial(3, 1),
        trial(4, 2),
        trial(5, 3),
    ]
    assert surplus(trials, 3, lambda t: t.params["x"]) == {3, 5}
    assert surplus(trials, 3, None) == {4, 5}


# ---- the job side


def test_reporter_writes_every_kth_step_and_the_last(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path}/s.db"
    study = optuna.create_study(study_name="s", storage=url)
    trial = study.ask()
    trial_id = study._storage.get_trial_id_from_study_id_trial_number(study._study_id, trial.number)
    with open_reporter({"storage": url, "study": "s", "id": trial_id, "report_every": 3}) as reporter:
        assert isinstance(reporter, TrialReporter)
        for step in range(11):
            reporter.report(step, 1.0 / (step + 1))
            assert not reporter.should_prune()  # no pruner stored with the study: never prune
        reporter.set_user_attrs({"final": 0.5})
    frozen = study.trials[0]
    assert sorted(frozen.intermediate_values) == [0, 3, 6, 9, 10]
    assert frozen.user_attrs["final"] == 0.5
    assert isinstance(open_reporter({"storage": None, "study": None, "id": None}), NullReporter)
    assert isinstance(open_reporter(None), NullReporter)


# ---- real sweeps of the toy app (subprocesses)


def run_app(tmp_path: Path, *args: str, wait: bool = True, sweep_dir: str = "sweep"):
    command = [sys.executable, str(APP), "-m", f"hydra.sweep.dir={tmp_path / sweep_dir}", *args]
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    if not wait:
        return subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)


def load(tmp_path: Path, sweep_dir: str = "sweep") -> optuna.Study:
    return optuna.load_study(study_name=STUDY, storage=f"sqlite:///{tmp_path / sweep_dir / 'optuna.db'}")


def counted(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    ended = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
    return [t for t in study.trials if t.state in ended and "discarded" not in t.user_attrs]


def ok(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert result.returncode == 0, result.stderr[-3000:]
    return result


TPE = ["x=interval(0, 4)", "opt=adam,sgd", "layers=choice([10,10],[15,10],[25])"]


@pytest.mark.slow
def test_tpe_sweep_into_sqlite(tmp_path: Path) -> None:
    result = ok(run_app(tmp_path, *TPE, "hydra.sweeper.n_trials=6", "hydra.sweeper.n_jobs=2"))
    assert (tmp_path / "sweep" / "optuna.db").is_file()  # the default storage: sqlite:///${hydra.sweep.dir}/...
    study = load(tmp_path)
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 6
    for trial in study.trials:
        assert sorted(trial.intermediate_values) == list(range(10))
        values = [trial.intermediate_values[s] for s in range(10)]
        assert values == sorted(values, reverse=True) and trial.value == values[-1]
        assert trial.params["layers"] in ("[10,10]", "[15,10]", "[25]")
        assert trial.user_attrs["epochs_trained"] == 10 and trial.user_attrs["final_loss"] == trial.value
        assert Path(trial.user_attrs["job_dir"]) == tmp_path / "sweep" / str(trial.number)
    assert "trials 6/6 done, 0 running, 0 failed, 0 pruned | best " in result.stderr
    assert result.stdout == ""  # the jobs log to their files; Hydra's launcher lines are dropped


@pytest.mark.slow
@pytest.mark.parametrize("sampler", ["cmaes", "random"])
def test_other_samplers_run(tmp_path: Path, sampler: str) -> None:
    ok(
        run_app(
            tmp_path,
            "x=interval(0, 4)",
            "opt=adam,sgd",
            f"hydra.sweeper.sampler.type={sampler}",
            "hydra.sweeper.sampler.seed=0",
            "hydra.sweeper.n_trials=5",
        )
    )
    trials = load(tmp_path).trials
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 5
    assert all(0 <= t.params["x"] <= 4 for t in trials)
    assert len({t.params["x"] for t in trials}) == 5


@pytest.mark.slow
def test_bruteforce_visits_each_point_once(tmp_path: Path) -> None:
    ok(
        run_app(
            tmp_path,
            "x=range(0, 3)",
            "opt=adam,sgd",
            "hydra.sweeper.sampler.type=bruteforce",
            "hydra.sweeper.n_trials=50",
        )
    )
    trials = load(tmp_path).trials
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 6  # capped at the size of the space
    assert sorted((t.params["x"], t.params["opt"]) for t in trials) == [
        (x, o) for x in range(3) for o in ("adam", "sgd")
    ]


@pytest.mark.slow
def test_rerun_tops_up(tmp_path: Path) -> None:
    ok(run_app(tmp_path, *TPE, "hydra.sweeper.n_trials=4", "hydra.sweeper.sampler.seed=1"))
    before = [(t.number, t.params, t.value, t.datetime_complete) for t in load(tmp_path).trials]
    ok(run_app(tmp_path, *TPE, "hydra.sweeper.n_trials=6", "hydra.sweeper.sampler.seed=1"))
    after = load(tmp_path).trials
    assert len(after) == 6 and all(t.state == TrialState.COMPLETE for t in after)
    assert [(t.number, t.params, t.value, t.datetime_complete) for t in after[:4]] == before
    ok(run_app(tmp_path, *TPE, "hydra.sweeper.n_trials=6"))  # already there: nothing to do
    assert len(load(tmp_path).trials) == 6


@pytest.mark.slow
def test_a_seeded_grid_sweep_runs_the_same_points_every_time(tmp_path: Path) -> None:
    """n_trials below the grid's size: a seed fixes which points run (and unseeded sweeps still differ)."""
    args = ["x=range(0, 40)", "hydra.sweeper.sampler.type=grid", "hydra.sweeper.n_trials=3"]
    points = []
    for name in ("a", "b", "c"):
        seed = ["hydra.sweeper.sampler.seed=7"] if name != "c" else []
        ok(run_app(tmp_path, *args, *seed, sweep_dir=name))
        points.append(sorted(t.params["x"] for t in counted(load(tmp_path, name))))
    assert len(points[0]) == 3 and points[0] == points[1]
    assert points[2] != points[0]  # 1 chance in 9880 that an unseeded draw repeats the seeded one


PRUNERS = {
    "median": ["hydra.sweeper.pruner.n_startup_trials=2", "hydra.sweeper.pruner.n_warmup_steps=2"],
    "hyperband": ["hydra.sweeper.pruner.min_resource=2", "hydra.sweeper.pruner.max_resource=12"],
}


@pytest.mark.slow
@pytest.mark.parametrize("pruner", sorted(PRUNERS))
def test_pruning_cuts_epochs(tmp_path: Path, pruner: str) -> None:
    args = [
        "x=interval(0, 6)",
        "epochs=12",
        "hydra.sweeper.n_trials=8",
        "hydra.sweeper.sampler.type=random",
        "hydra.sweeper.sampler.seed=0",
    ]
    ok(run_app(tmp_path, *args, sweep_dir="plain"))
    ok(run_app(tmp_path, *args, f"hydra.sweeper.pruner.type={pruner}", *PRUNERS[pruner], sweep_dir="pruned"))

    def epochs(study: optuna.Study) -> int:
        return sum(len(t.intermediate_values) for t in study.trials)

    plain, pruned = load(tmp_path, "plain"), load(tmp_path, "pruned")
    assert epochs(plain) == 8 * 12
    assert any(t.state == TrialState.PRUNED for t in pruned.trials)
    assert epochs(pruned) < epochs(plain)
    assert [t.params for t in pruned.trials] == [t.params for t in plain.trials]  # the same seeded draws


@pytest.mark.slow
def test_failing_jobs_become_fail_trials(tmp_path: Path) -> None:
    ok(
        run_app(
            tmp_path,
            "mode=ok,raise,diverge,prune",
            "hydra.sweeper.sampler.type=grid",
            "hydra.sweeper.max_failure_rate=1.0",
        )
    )
    trials = {t.params["mode"]: t for t in load(tmp_path).trials}
    assert trials["ok"].state == TrialState.COMPLETE
    assert trials["prune"].state == TrialState.PRUNED
    assert trials["raise"].state == TrialState.FAIL
    assert trials["raise"].user_attrs["fail_reason"] == "RuntimeError: the toy job was told to fail"
    assert trials["diverge"].state == TrialState.FAIL
    assert trials["diverge"].user_attrs["fail_reason"] == "the job returned NaN"
    assert all("job_dir" in t.user_attrs for t in trials.values())


@pytest.mark.slow
def test_too_many_failures_stop_the_sweep(tmp_path: Path) -> None:
    result = run_app(
        tmp_path,
        "x=interval(0, 1)",
        "mode=raise",
        "hydra.sweeper.n_trials=8",
        "hydra.sweeper.max_failure_rate=0.25",
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1].startswith("error: hydra.sweeper.max_failure_rate: 3 of the 8 trials")
    assert len(load(tmp_path).trials) == 3


@pytest.mark.slow
def test_journal_storage(tmp_path: Path) -> None:
    path = tmp_path / "journal.log"
    ok(run_app(tmp_path, "x=interval(0, 4)", "hydra.sweeper.n_trials=3", f"hydra.sweeper.storage=journal:{path}"))
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.load_study(study_name=STUDY, storage=storage)
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 3
    assert all(len(t.intermediate_values) == 10 for t in study.trials)


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A sweep dir holding a small finished study (minimize; x an interval, opt a choice)."""
    tmp_path = tmp_path_factory.mktemp("stored")
    ok(run_app(tmp_path, "x=interval(0, 4)", "opt=adam,sgd", "hydra.sweeper.n_trials=2"))
    return tmp_path


BAD_INPUT = {
    "unknown key": (["nope=interval(0, 1)"], "error: nope: 'nope' is not in the job config"),
    "unknown key in params": (
        ["+hydra.sweeper.params.nope='1,2'"],
        "error: hydra.sweeper.params.nope: 'nope' is not",
    ),
    "malformed on the command line": (["x=interval(0,"], "error: x: cannot parse 'x=interval(0,'"),
    "malformed in params": (
        ["+hydra.sweeper.params.x='interval(0,'"],
        "error: hydra.sweeper.params.x: cannot parse",
    ),
    "direction mismatch": (
        ["x=interval(0, 4)", "hydra.sweeper.direction=maximize"],
        "error: hydra.sweeper.direction: 'maximize' but study 'app'",
    ),
    "grid of an interval": (
        ["x=interval(0, 4)", "hydra.sweeper.sampler.type=grid"],
        "error: x: an interval has no",
    ),
    "changed choices": (
        ["x=interval(0, 4)", "opt=adam,rmsprop"],
        "error: opt: differs from its distribution",
    ),
    "another configuration": (
        ["x=interval(0, 4)", "opt=adam,sgd", "epochs=3"],
        "error: epochs: differs from the configuration of study 'app' in sqlite:///",
    ),
    "unknown sampler": (
        ["hydra.sweeper.sampler.type=tpee"],
        "error: hydra.sweeper.sampler.type: unknown sampler",
    ),
    "unknown sampler key": (
        ["+hydra.sweeper.sampler.n_ei=3"],
        "error: hydra.sweeper.sampler.n_ei: unknown key (known: type, seed, ",
    ),
    "sampler class that is not there": (
        ["+hydra.sweeper.sampler._target_=optuna.samplers.NoSuchSampler"],
        "error: hydra.sweeper.sampler._target_: cannot import 'optuna.samplers.NoSuchSampler'",
    ),
    "argument the sampler class lacks": (
        ["+hydra.sweeper.sampler._target_=optuna.samplers.RandomSampler", "+hydra.sweeper.sampler.n_ei=3"],
        "error: hydra.sweeper.sampler.n_ei: is not an argument of optuna.samplers.RandomSampler",
    ),
    "unreachable storage": (
        ["x=interval(0, 4)", "hydra.sweeper.storage=sqlite:////dev/null/x.db"],
        "error: hydra.sweeper.storage: cannot create /dev/null",
    ),
    "no driver": (
        ["x=interval(0, 4)", "hydra.sweeper.storage='postgresql://nobody@127.0.0.1:9/none'"],
        "error: hydra.sweeper.storage: cannot open postgresql://",
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", BAD_INPUT)
def test_bad_input_is_one_line_exit_2_and_leaves_the_storage(stored: Path, case: str) -> None:
    args, message = BAD_INPUT[case]
    db = stored / "sweep" / "optuna.db"
    digest = hashlib.sha256(db.read_bytes()).hexdigest()
    result = run_app(stored, *args)
    assert result.returncode == 2, result.stderr[-3000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(message), result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert hashlib.sha256(db.read_bytes()).hexdigest() == digest


def test_a_long_range_is_never_materialised() -> None:
    """range(1, 20000000) once became a 4.9 GB tuple; an int range stays a lazy range, a float range is capped
    (a fresh process with 1 GiB more memory than its imports and a 60 s time cap)."""
    from capped import run_capped

    proc = run_capped(
        "x = space('x=range(1, 20000000)').params['x']\n"
        "print(type(x.points).__name__, len(x.points), x.distribution.low, x.distribution.high)\n"
        "for call in (lambda: space('x=range(1, 2e7)'), lambda: space('x=range(1, 20000000)').grid()):\n"
        "    try:\n"
        "        call()\n"
        "    except Exception as err:\n"
        "        print(err)\n",
        memory_gb=1.0,
        setup="from hydra.core.override_parser.overrides_parser import OverridesParser\n"
        "from hydra_plugins.retarget_lab_sweeper._params import parse_search_space\n"
        "space = lambda *a: parse_search_space({}, list(a), OverridesParser.create())\n",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.splitlines() == [
        "range 19999999 1 19999999",
        "x: range(1, 20000000.0, 1) has 19999999 points, at most 100000; use interval()",
        "hydra.sweeper.params: the grid has 19999999 points, at most 1000000; sample it instead",
    ]
