"""Secrets: a password in the storage URL is masked in every message and log and never written to a job's
config (.hydra/*.yaml, config.json), multirun.yaml or the study; the URL may come from $RETARGET_LAB_STORAGE.

The password-protected storage is SQLite behind a dialect that checks the password (tests/fixtures/sqlitepw.py),
so the real app runs a real sweep whose jobs can only reach the study with the full URL."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from urllib.parse import quote

import optuna
import pytest
from helpers import ROOT, run_cli
from optuna.trial import TrialState

from retarget_lab.errors import RetargetError
from retarget_lab.sweep.trial import check_url, mask_url, scrub, unmask_url, url_secrets

FIXTURES = ROOT / "tests" / "fixtures"
PASSWORD = "hunter2"
# The real app's entry point, in a process that knows the sqlitepw dialect.
MAIN = "import sys, sqlitepw; from retarget_lab.cli.app import main; main()"
GRID = [
    "hydra/sweeper=retarget_optuna",
    "hydra.sweeper.sampler.type=grid",
    "model.kernel=choice(linear,cubic)",
    "model.shape_search=false",
    "hydra.sweeper.study_name=secret",
]


def app(cwd: Path, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    full_env = {**os.environ, "PYTHONPATH": str(FIXTURES), **(env or {})}
    command = [sys.executable, "-c", MAIN, "-m", f"hydra.sweep.dir={cwd / 'sweep'}", *GRID, *args]
    return subprocess.run(command, cwd=cwd, env=full_env, capture_output=True, text=True, timeout=300)


def files_holding(root: Path, secret: str) -> list[str]:
    return [str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and secret.encode() in p.read_bytes()]


def test_mask_scrub_unmask(monkeypatch: pytest.MonkeyPatch) -> None:
    url = "postgresql://ann:s3:cret@db:5432/rl?sslmode=require"
    assert mask_url(url) == "postgresql://ann:***@db:5432/rl?sslmode=require"
    assert mask_url("sqlite:////a/b.db") == "sqlite:////a/b.db" and mask_url("/a/b.journal") == "/a/b.journal"
    assert scrub(f"cannot open {url}: FATAL for ann:s3:cret@db", url) == (
        "cannot open postgresql://ann:***@db:5432/rl?sslmode=require: FATAL for ann:***@db"
    )
    monkeypatch.setenv("RETARGET_LAB_STORAGE", url)
    assert unmask_url(mask_url(url)) == url
    monkeypatch.setenv("RETARGET_LAB_STORAGE", "postgresql://ann:other@elsewhere/rl")
    with pytest.raises(RetargetError, match=r"^trial.storage: postgresql://ann:\*\*\*@db.* set RETARGET_LAB_STORAGE"):
        unmask_url(mask_url(url))


# Every form a secret takes in a URL (never connected): (URL, its secret as decoded, the masked URL).
FORMS = [
    ("postgresql://ann:s3cret@db/rl", "s3cret", "postgresql://ann:***@db/rl"),
    ("postgresql://ann:pa/ss@db:5432/rl", "pa/ss", "postgresql://ann:***@db:5432/rl"),
    ("postgresql://ann:pa:ss:w@db/rl?sslmode=require", "pa:ss:w", "postgresql://ann:***@db/rl?sslmode=require"),
    ("postgresql+psycopg2://ann:p%40ss%2Fw%3A0@db/rl", "p@ss/w:0", "postgresql+psycopg2://ann:***@db/rl"),
    ("postgresql://ann:p%40ss/w@db/rl", "p@ss/w", "postgresql://ann:***@db/rl"),
    ("postgresql://ann@db/rl?password=hunter%2F2&sslmode=require", "hunter/2", None),
    ("postgresql://db/rl?user=ann&PASSWORD=x%26y", "x&y", None),
    ("postgresql://:tok3n@db/rl", "tok3n", "postgresql://:***@db/rl"),
    ("mysql+pymysql://ann:%25weird%25@db/rl", "%weird%", "mysql+pymysql://ann:***@db/rl"),
]


@pytest.mark.parametrize(("url", "secret", "masked"), FORMS)
def test_every_form_of_a_secret_is_masked(url: str, secret: str, masked: str | None, monkeypatch) -> None:
    """Parsed as SQLAlchemy parses it to connect: the mask holds no form of the secret (as given, %-escaped or
    decoded), is stable, and the job side gets the full URL back from $RETARGET_LAB_STORAGE."""
    shown = mask_url(url)
    assert "***" in shown and mask_url(shown) == shown
    if masked is not None:
        assert shown == masked
    forms = {secret, *url_secrets(url)}
    assert secret in url_secrets(url)
    assert not any(form in shown for form in forms)
    message = scrub(f"cannot open {url}: connection to {url.split('://')[1]} refused for {secret}", url)
    assert not any(form in message for form in forms) and shown in message
    monkeypatch.setenv("RETARGET_LAB_STORAGE", url)
    assert unmask_url(shown) == url


def test_a_raw_at_sign_in_a_password_is_refused_masked() -> None:
    """SQLAlchemy splits `ann:p@ss@db` at the first @ (host 'ss@db'): masked anyway, and refused before use."""
    url = "postgresql://ann:p@ss@db/rl"
    assert mask_url(url) == "postgresql://ann:***@db/rl" and "ss" not in mask_url(url).replace("postgresql", "")
    with pytest.raises(RetargetError, match=r"^hydra.sweeper.storage: postgresql://ann:\*\*\*@db/rl: the password"):
        check_url(url, "hydra.sweeper.storage")


def test_urls_without_a_secret_are_unchanged() -> None:
    for url in ("sqlite:////a/b.db", "sqlite:///rel.db", "/a/b.journal", "journal:/a/b.log", "postgresql://ann@db/rl"):
        assert mask_url(url) == url and url_secrets(url) == [] and scrub(f"x {url}", url) == f"x {url}"


@pytest.mark.slow
@pytest.mark.parametrize("given", ["command line", "environment", "sweep file"])
def test_a_password_is_never_written(tmp_path: Path, given: str) -> None:
    check_nothing_written(tmp_path, given, f"sqlitepw://ann:{PASSWORD}@/{tmp_path}/study.db", PASSWORD)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("given", "password", "form"),
    [
        ("command line", "hu/nt:er@2", "escaped"),  # every character the regex mask let through
        ("environment", "pa:ss/w", "raw"),
        ("command line", "query/pw:1", "query"),
        ("environment", "query/pw:1", "query"),
    ],
)
def test_a_password_of_any_form_is_never_written(tmp_path: Path, given: str, password: str, form: str) -> None:
    """The jobs connect (the dialect checks the password) with the masked URL in their configs and the full one
    in $RETARGET_LAB_STORAGE; nothing under tmp_path holds the password in any form."""
    if form == "escaped":
        url = f"sqlitepw://ann:{quote(password, safe='')}@/{tmp_path}/study.db"
    elif form == "raw":
        url = f"sqlitepw://ann:{password}@/{tmp_path}/study.db"
    else:
        url = f"sqlitepw://ann@/{tmp_path}/study.db?password={quote(password, safe='')}"
    check_nothing_written(tmp_path, given, url, password)


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None, reason="no submitit")
@pytest.mark.parametrize("given", ["command line", "environment"])
def test_submitit_job_folders_hold_no_password(tmp_path: Path, given: str) -> None:
    """Hydra's submitit launcher, locally: the SLURM launcher's path (the launcher, its config and Hydra's state
    pickled into `.submitit/<job>/`, each job a new process that reaches the study through $RETARGET_LAB_STORAGE),
    without SLURM. The job processes learn the dialect from a sitecustomize."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text("import sqlitepw\n")
    password = "sub/mit:it"  # raw: the regex mask printed and copied it
    url = f"sqlitepw://ann:{password}@/{tmp_path}/study.db"
    check_nothing_written(tmp_path, given, url, password, "hydra/launcher=submitit_local", path=site)
    submitted = list((tmp_path / "sweep" / ".submitit").rglob("*_submitted.pkl"))
    assert len(submitted) == 2  # the two jobs' pickles, checked by check_nothing_written with everything else
    assert all(mask_url(url).encode() in p.read_bytes() for p in submitted)  # they carry the masked URL


def check_nothing_written(
    tmp_path: Path, given: str, url: str, password: str, *args: str, path: Path | None = None
) -> None:
    env = {"SQLITEPW_PASSWORD": password}
    if path is not None:
        env["PYTHONPATH"] = f"{path}{os.pathsep}{FIXTURES}"
    if given == "command line":
        result = app(tmp_path, f"hydra.sweeper.storage='{url}'", *args, env=env)
    elif given == "environment":
        result = app(tmp_path, *args, env={**env, "RETARGET_LAB_STORAGE": url})
    else:
        sweep_file = tmp_path / "conf" / "secret" / "db.yaml"
        sweep_file.parent.mkdir(parents=True)
        sweep_file.write_text(f"# @package _global_\nhydra:\n  sweeper:\n    storage: {url}\n")
        result = app(tmp_path, f"hydra.searchpath=[file://{tmp_path / 'conf'}]", "+secret=db", env=env)
        sweep_file.unlink()  # the user's file holds the password; nothing the sweep wrote may
    assert result.returncode == 0, result.stderr[-3000:]
    forms = [password, *url_secrets(url)]
    assert not any(f in result.stdout + result.stderr for f in forms)
    assert f"study 'secret' in {mask_url(url)}: 0/2" in result.stderr and "***" in mask_url(url)
    # The jobs reached the study (their values and metrics are there) with the masked URL in their configs.
    sys.path.insert(0, str(FIXTURES))
    try:
        import sqlitepw  # noqa: F401 - the dialect, for this process
    finally:
        sys.path.remove(str(FIXTURES))
    os.environ["SQLITEPW_PASSWORD"] = password
    try:
        study = optuna.load_study(study_name="secret", storage=url)
    finally:
        del os.environ["SQLITEPW_PASSWORD"]
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
    assert all("mse/val/overall" in t.user_attrs for t in study.trials)
    job = Path(study.trials[0].user_attrs["job_dir"])
    assert mask_url(url) in (job / "config.json").read_text()
    assert mask_url(url) in (job / ".hydra" / "overrides.yaml").read_text()
    assert mask_url(url) in (job / ".hydra" / "config.yaml").read_text()
    # multirun.yaml, .hydra/*.yaml, config.json, logs, the study (its trials' stored configs, the study's attrs)
    assert [(f, files_holding(tmp_path, f)) for f in forms if files_holding(tmp_path, f)] == []


@pytest.mark.slow
def test_a_password_is_masked_in_errors(tmp_path: Path) -> None:
    url = f"postgresql://ann:{PASSWORD}@127.0.0.1:9/none"
    result = run_cli(
        "retarget-lab",
        "-m",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        *GRID,
        f"hydra.sweeper.storage='{url}'",
        cwd=tmp_path,
    )
    assert result.returncode == 2 and PASSWORD not in result.stdout + result.stderr
    assert result.stderr.startswith("error: hydra.sweeper.storage: cannot open postgresql://ann:***@127.0.0.1:9/none")
    report = run_cli("retarget-lab-report", "--storage", url, "--out", str(tmp_path / "r"), cwd=tmp_path)
    assert report.returncode == 2 and PASSWORD not in report.stdout + report.stderr
    assert report.stderr.startswith("error: postgresql://ann:***@127.0.0.1:9/none: cannot open the storage")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("url", "given"),
    [
        ("postgresql://ann:pa/ss:w0rd@127.0.0.1:9/none", "command line"),
        ("postgresql://ann:pa%2Fss%40w0rd@127.0.0.1:9/none", "environment"),
        ("postgresql://ann@127.0.0.1:9/none?password=pa%2Fss%3Aw0rd&sslmode=disable", "environment"),
        ("postgresql://ann:pa@ss@127.0.0.1:9/none", "command line"),  # a raw @: refused before connecting
    ],
)
def test_every_form_is_masked_in_errors(tmp_path: Path, url: str, given: str) -> None:
    """A PostgreSQL URL that is never reached (port 9): the sweeper's and the report's one-line errors hold the
    masked URL and no form of the secret, from the command line or $RETARGET_LAB_STORAGE."""
    env = {"RETARGET_LAB_STORAGE": url} if given == "environment" else {}
    args = [] if env else [f"hydra.sweeper.storage='{url}'"]
    result = run_cli("retarget-lab", "-m", f"hydra.sweep.dir={tmp_path / 'sweep'}", *GRID, *args, cwd=tmp_path, env=env)
    forms = url_secrets(url)
    printed = result.stdout + result.stderr
    assert result.returncode == 2 and forms and not any(f in printed for f in forms), printed[-2000:]
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]  # one line
    assert result.stderr.startswith("error: hydra.sweeper.storage: ") and mask_url(url) in result.stderr
    report = run_cli("retarget-lab-report", "--storage", url, "--out", str(tmp_path / "r"), cwd=tmp_path)
    printed = report.stdout + report.stderr
    assert report.returncode == 2 and not any(f in printed for f in forms) and mask_url(url) in printed, printed
