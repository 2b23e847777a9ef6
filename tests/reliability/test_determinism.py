"""Reliability, determinism: the same config and seed give bit-identical outputs from fresh processes, under 1 and
2 threads (OMP / MKL / OpenBLAS / torch), for the ANN and the RBFN. Only `fit_seconds` may differ."""

from __future__ import annotations

import json
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from helpers import run_cli

THREAD_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "TORCH_NUM_THREADS",
)
MODELS = {
    "ann": ["model=ann", "model.epochs=150"],
    "rbfn": ["model=rbfn"],
}
RUNS = {"1-thread": 1, "2-threads": 2}  # two fresh processes (same-thread reruns: tests/test_app.py)
FILES = ("curves.parquet", "predictions.csv", "shape_search.csv", "config.json")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Path]:
    jobs = [(model, run) for model in MODELS for run in RUNS]
    root = tmp_path_factory.mktemp("determinism")

    def one(job: tuple[str, str]) -> Path:
        model, run = job
        out = root / model / run
        env = dict.fromkeys(THREAD_VARS, str(RUNS[run]))
        proc = run_cli("retarget-lab", f"hydra.run.dir={out}", *MODELS[model], env=env)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return out

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(jobs, pool.map(one, jobs)))


def _metrics(out: Path) -> dict:
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics.pop("fit_seconds") > 0
    metrics.pop("provenance")  # what ran, not what it computed (its dirty flag follows edits made meanwhile)
    return metrics


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_bit_identical_across_processes_and_thread_counts(runs: dict[tuple[str, str], Path], model: str) -> None:
    outs = [runs[model, run] for run in RUNS]
    reference = _metrics(outs[0])
    compared = 0
    for out in outs[1:]:
        assert _metrics(out) == reference  # floats parsed back from JSON's shortest repr: equal means bitwise
        compared += 1
        for name in FILES:
            if (outs[0] / name).exists() or (out / name).exists():
                assert (out / name).read_bytes() == (outs[0] / name).read_bytes(), name
                compared += 1
    if model == "ann":
        assert (outs[0] / "curves.parquet").is_file()
    else:
        assert (outs[0] / "shape_search.csv").is_file()
    out = Path(tempfile.gettempdir()) / "retarget_lab_reliability" / f"determinism-{model}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    counts = {"processes": len(outs), "thread_counts": sorted(set(RUNS.values())), "comparisons": compared}
    out.write_text(json.dumps(counts) + "\n")
    print(f"reliability counts ({model}): {counts}")
