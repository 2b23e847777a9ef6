"""Helpers the cluster benchmarks share (cluster_jobs.py, journal_vs_postgres.py): the throwaway cluster's
PostgreSQL URL and a study's values by params, to check two runs computed the same trials."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import optuna

from retarget_lab.sweep.trial import open_storage

ROOT = Path(__file__).resolve().parents[1]


def cluster_url() -> str:
    """The PostgreSQL URL `scripts/cluster.sh status` prints, or exit with how to start the cluster."""
    done = subprocess.run(["bash", str(ROOT / "scripts" / "cluster.sh"), "status"], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit("the cluster is not up: bash scripts/cluster.sh up")
    return done.stdout.strip().splitlines()[-1]


def values(url: str, study: str) -> dict[str, float]:
    """Each trial's value, keyed by its params (JSON, sorted keys)."""
    trials = optuna.load_study(study_name=study, storage=open_storage(url)).get_trials()
    return {json.dumps(t.params, sort_keys=True): t.value for t in trials}
