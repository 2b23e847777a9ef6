"""Every console script's argument errors are one line `error: <option or command>: <problem>`, exit status 2.

argparse alone prints its usage block before `prog: error: ...`; retarget_lab.cli.arguments.OneLineParser turns
that into the project's one line. Each command is tried with several kinds of bad arguments (a missing
positional, an unknown flag, a value of the wrong type, a value out of range), in-process: no files are read
before the arguments are checked.
"""

from __future__ import annotations

from importlib.metadata import entry_points

import pytest

SCRIPTS = {ep.name: ep for ep in entry_points(group="console_scripts") if ep.value.startswith("retarget_lab.")}

CASES = [
    ("retarget-lab-export-session", [], "retarget-lab-export-session", "the following arguments are required"),
    ("retarget-lab-export-session", ["out", "--seed", "abc"], "--seed", "invalid int value: 'abc'"),
    ("retarget-lab-export-session", ["out", "--seed", "4294967296"], "--seed", "must be an integer seed in"),
    ("retarget-lab-export-session", ["out", "--seed", "-1"], "--seed", "must be an integer seed in"),
    ("retarget-lab-export-session", ["out", "--overwrite-all"], "retarget-lab-export-session", "unrecognized"),
    ("retarget-lab-retarget", ["model"], "retarget-lab-retarget", "the following arguments are required"),
    ("retarget-lab-retarget", ["m", "t", "--out", "o", "--plausibility", "1e300"], "--plausibility", "(0, 100]"),
    ("retarget-lab-retarget", ["m", "t", "--out", "o", "--plausibility", "-3"], "--plausibility", "(0, 100]"),
    ("retarget-lab-retarget", ["m", "t", "--out", "o", "--max-gap", "x"], "--max-gap", "invalid float value"),
    ("retarget-lab-preview", [], "retarget-lab-preview", "the following arguments are required"),
    ("retarget-lab-preview", ["w.csv", "--every", "abc"], "--every", "invalid int value: 'abc'"),
    ("retarget-lab-preview", ["w.csv", "--frame", "1.5"], "--frame", "invalid int value: '1.5'"),
    ("retarget-lab-report", ["--nope"], "retarget-lab-report", "unrecognized arguments: --nope"),
    ("retarget-lab-report", ["--paper", "--seeds", "many"], "--seeds", "invalid int value: 'many'"),
    ("retarget-lab-report", ["--paper", "--seeds", "100000"], "--seeds", "must be an integer in [1, 100]"),
    ("retarget-lab-compare", [], "retarget-lab-compare", "the following arguments are required"),
    ("retarget-lab-compare", ["a", "--out"], "--out", "expected one argument"),
    ("retarget-lab-suggest-poses", ["m"], "retarget-lab-suggest-poses", "the following arguments are required"),
    ("retarget-lab-suggest-poses", ["m", "t", "--n", "ten"], "--n", "invalid int value: 'ten'"),
    ("retarget-lab-suggest-poses", ["m", "t", "--min-gap", "inf"], "--min-gap", "finite number of seconds"),
    ("retarget-lab-suggest-poses", ["m", "t", "--min-gap", "nan"], "--min-gap", "finite number of seconds"),
]


def entry(script: str):
    return SCRIPTS[script].load()


@pytest.mark.parametrize(("script", "argv", "where", "problem"), CASES, ids=[f"{c[0]}:{' '.join(c[1])}" for c in CASES])
def test_a_bad_argument_is_one_line(script, argv, where, problem, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # nothing may be written; a wrongly accepted command writes here, not in the repo
    with pytest.raises(SystemExit) as stop:
        entry(script)(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert err.count("\n") == 1 and err.startswith(f"error: {where}: ") and problem in err, err
    assert not any(tmp_path.iterdir())


def test_every_console_script_but_the_hydra_app_is_tried() -> None:
    tried = {case[0] for case in CASES}
    assert tried == set(SCRIPTS) - {"retarget-lab"}  # the app's overrides: tests/reliability/test_typed_options.py
