"""Trials in MLflow (docs/tracking.md): `hydra.sweeper.callbacks` with retarget_lab.sweep.callbacks.MLflowLogger
in real `retarget-lab -m` sweeps, the runs read back with MLflow's own client, from the local store inside the
sweep folder (a population sweep: its trials are told one by one) and from a real `mlflow server` on 127.0.0.1
(a sweep of one trial per job). Needs the [mlflow] extra (under CI=true its absence fails these tests)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import optuna
import pytest
from helpers import run_cli
from optuna.trial import TrialState

import retarget_lab
from retarget_lab.sweep.trial import open_storage

pytestmark = pytest.mark.slow
if os.environ.get("CI") != "true":
    pytest.importorskip("mlflow")
from mlflow.tracking import MlflowClient  # noqa: E402 - after the skip

BIN = Path(sys.executable).parent
LOGGER = "hydra.sweeper.callbacks=[{_target_:retarget_lab.sweep.callbacks.MLflowLogger"
POPULATION = (  # 4 grid points trained as one population job, 20 epochs: ~2 s of training
    "+sweeps=ann_search",
    "~hydra.sweeper.params.network",
    "region=upper",
    "model.hidden=[5],[10]",
    "preprocess.pca_variance=0.85,0.9",
    "model.epochs=20",
    "trial.report_every=5",
    "trial.workers=1",
    "hydra.sweeper.n_trials=4",
    "hydra.sweeper.n_jobs=4",
)
SINGLE = (  # one trial per job (no population), 2 trials
    "-m",
    "hydra/sweeper=retarget_optuna",
    "model=ann",
    "region=eyes",
    "model.epochs=20",
    "trial.report_every=10",
    "hydra.sweeper.sampler.type=grid",
    "hydra.sweeper.n_trials=2",
    "model.hidden=[5],[10]",
)


def runs_of(client: MlflowClient, experiment: str) -> dict[int, object]:
    found = client.get_experiment_by_name(experiment)
    assert found is not None, f"no MLflow experiment {experiment!r}"
    runs = client.search_runs([found.experiment_id], max_results=1000)
    return {int(r.data.tags["optuna.trial"]): r for r in runs}


def check_runs(client: MlflowClient, study: optuna.Study) -> None:
    """One run per trial: params, final value and metrics, the reported curve as steps, provenance."""
    runs = runs_of(client, study.study_name)
    trials = study.get_trials()
    assert sorted(runs) == [t.number for t in trials] and all(t.state == TrialState.COMPLETE for t in trials)
    for trial in trials:
        run = runs[trial.number]
        assert run.info.status == "FINISHED"
        assert run.data.params == {k: str(v) for k, v in trial.params.items()}
        assert run.data.metrics["value"] == pytest.approx(trial.value, rel=1e-12)
        assert run.data.metrics["mse/val/overall"] == pytest.approx(trial.user_attrs["mse/val/overall"], rel=1e-12)
        curve = client.get_metric_history(run.info.run_id, "objective")
        assert {m.step: m.value for m in curve} == pytest.approx(trial.intermediate_values, rel=1e-12)
        assert len(curve) >= 2
        assert run.data.tags["provenance.retarget_lab"] == retarget_lab.__version__
        assert run.data.tags["optuna.study"] == study.study_name and run.data.tags["optuna.state"] == "COMPLETE"


def test_a_population_sweep_logs_every_trial_to_the_local_store_in_the_sweep_folder(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    result = run_cli("retarget-lab", "-m", *POPULATION, LOGGER + "}]", f"hydra.sweep.dir={out}")
    assert result.returncode == 0, result.stderr[-3000:]
    study = optuna.load_study(study_name="ann_search", storage=open_storage(str(out / "optuna.journal")))
    assert len(study.get_trials()) == 4
    assert (out / "mlflow.db").is_file()
    check_runs(MlflowClient(tracking_uri=f"sqlite:///{out / 'mlflow.db'}"), study)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def mlflow_server(tmp_path: Path):
    """`mlflow server` on 127.0.0.1 (a free port), its runs in a SQLite file and its artifacts in tmp_path."""
    port = free_port()
    store = tmp_path / "server"
    store.mkdir()
    args = [str(BIN / "mlflow"), "server", "--host", "127.0.0.1", "--port", str(port), "--workers", "1"]
    args += ["--backend-store-uri", f"sqlite:///{store / 'mlflow.db'}", "--artifacts-destination", str(store / "a")]
    log = (store / "server.log").open("w")
    proc = subprocess.Popen(args, cwd=store, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2) as answer:
                    if answer.status == 200:
                        break
            except OSError:
                pass
            assert proc.poll() is None, (store / "server.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "mlflow server did not answer"
            time.sleep(0.5)
        yield url
    finally:
        os.killpg(proc.pid, signal.SIGTERM)  # its own session: the server and its workers
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:  # a loaded machine: its workers may take longer to stop
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        log.close()


def test_a_sweep_logs_to_an_mlflow_server_on_loopback(tmp_path: Path, mlflow_server: str) -> None:
    out = tmp_path / "sweep"
    args = ["retarget-lab", *SINGLE, "hydra.sweeper.study_name=served", f"hydra.sweep.dir={out}"]
    result = run_cli(*args, f"{LOGGER},tracking_uri:'{mlflow_server}'}}]")
    assert result.returncode == 0, result.stderr[-3000:]
    assert not (out / "mlflow.db").exists()  # the server has them
    study = optuna.load_study(study_name="served", storage=open_storage(f"sqlite:///{out / 'optuna.db'}"))
    check_runs(MlflowClient(tracking_uri=mlflow_server), study)
