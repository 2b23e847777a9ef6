"""`hydra/launcher=slurm` (conf/hydra/launcher/slurm.yaml): Hydra's submitit SLURM launcher, except for a job that
does not finish.

Hydra's launcher collects the results of a batch's jobs in order and raises at the first job that produced none
(cancelled with `scancel`, killed by a node failure or its time limit): the results of the jobs after it are
never read, although those jobs ran (or still run) and wrote their trials' values. This launcher waits for every
job and returns each its own JobReturn; one that did not finish returns a FAILED JobReturn whose value is a
`JobNotFinished` error naming the job and its SLURM state. The sweeper tells the trials of the jobs that finished
and marks those of a job that did not finish FAIL (interrupted, not counted), so that a re-run trains exactly
those (docs/cluster.md).

A sweeper stopped while its jobs run (Ctrl-C, SIGTERM: the sweeper turns both into a KeyboardInterrupt, or any
error while it waits) cancels them with `scancel` before it marks their trials FAIL (interrupted): they would
only run on for nothing and write to trials no longer theirs. Signals wait while sbatch or scancel runs, so a
submitted job is always one the launcher knows and a cancel always completes. (SIGKILL leaves them running.)

Its JobReturns raise a failed job's error without Hydra's "Error executing job with overrides: [...]" line on
stderr: the sweeper names the failed trials and the reason in its own lines.

A sweeper that runs as a SLURM job itself (scripts/sweep_job.sh sets $RETARGET_LAB_SWEEP_JOB to its job id) ties
its jobs to that job: they are named `rl-sweep-<id>` as the sweeper's job renames itself (so that
`scancel --name=rl-sweep-<id>` ends exactly this sweep), carry the comment `retarget-lab sweep <id>`, and each
first starts a watchdog that cancels its own job once the sweeper's job is no longer pending or running (a
sweeper killed with SIGKILL, its node lost, its time limit): nothing of the sweep outlives it (docs/cluster.md).

Registered only where hydra-submitit-launcher is installed (`pip install "retarget-lab[cluster]"`).
"""

# No `from __future__ import annotations`: Hydra's plugin scan runs this module before it is in sys.modules, where
# dataclasses cannot resolve string annotations (as in config.py).
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobReturn, JobStatus

from retarget_lab.errors import RetargetError

log = logging.getLogger(__name__)


SWEEP_JOB_ENV = "RETARGET_LAB_SWEEP_JOB"  # the SLURM job id of the sweeper's own job (scripts/sweep_job.sh)
WATCH_ENV = "RETARGET_LAB_SWEEP_WATCH_S"  # how often a tied job checks the sweeper's job (seconds, default 30)
# A tied job's first setup line: while the sweeper's job is pending or running (or scontrol cannot tell:
# a busy controller is no reason to cancel) the job goes on; once SLURM says it ended, or forgot it, the job
# cancels itself. In the background of the job's batch script, so SLURM ends it with the job.
WATCHDOG = (
    '( while :; do s=$(scontrol show job -o {parent} 2>&1); case "$s" in '
    "*JobState=PENDING*|*JobState=RUNNING*|*JobState=CONFIGURING*|*JobState=SUSPENDED*|*JobState=RESIZING*) ;; "
    "*JobState=*|*'Invalid job id'*) scancel \"$SLURM_JOB_ID\"; exit 0 ;; esac; sleep {every}; done ) "
    ">/dev/null 2>&1 &"
)


def sweep_job_name(parent: str) -> str:
    """The job name of a sweep run as SLURM job `parent`, its own and its trial jobs'."""
    return f"rl-sweep-{parent}"


def _tied(queue: dict[str, Any]) -> dict[str, Any]:
    """The launcher's parameters with, inside a sweeper job, its name, comment and watchdog line."""
    parent = os.environ.get(SWEEP_JOB_ENV, "").strip()
    if not parent:
        return queue
    every = os.environ.get(WATCH_ENV, "").strip() or "30"
    if not parent.isdigit() or not every.isdigit() or int(every) < 1:
        bad = SWEEP_JOB_ENV if not parent.isdigit() else WATCH_ENV
        raise RetargetError(bad, f"must be {'a SLURM job id' if bad == SWEEP_JOB_ENV else 'whole seconds >= 1'}")
    setup = [WATCHDOG.format(parent=parent, every=every), *(queue.get("setup") or [])]
    return queue | {"name": sweep_job_name(parent), "comment": f"retarget-lab sweep {parent}", "setup": setup}


class JobNotFinished(RuntimeError):
    """A launched job ended without a result (cancelled, failed node, time limit): its trials did not run out."""


try:
    from hydra_plugins.hydra_submitit_launcher.config import SlurmQueueConf
    from hydra_plugins.hydra_submitit_launcher.submitit_launcher import SlurmLauncher
except ImportError:  # the [cluster] extra is not installed: there is no SLURM launcher to offer
    SlurmLauncher = None

if SlurmLauncher is not None:

    class RetargetSlurmLauncher(SlurmLauncher):
        def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
            import submitit
            from hydra.core.singleton import Singleton
            from hydra.core.utils import filter_overrides
            from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf
            from omegaconf import OmegaConf

            # As SlurmLauncher.launch (hydra-submitit-launcher 1.2): the executor and its parameters.
            assert self.config is not None and len(job_overrides) > 0
            init_keys = {"max_num_timeout", "submitit_folder"}
            executor = submitit.AutoExecutor(
                cluster=self._EXECUTOR,
                folder=self.params["submitit_folder"],
                **{f"{self._EXECUTOR}_max_num_timeout": v for k, v in self.params.items() if k == "max_num_timeout"},
            )
            base = set(OmegaConf.structured(BaseQueueConf).keys())
            queue = _tied({k: v for k, v in self.params.items() if k not in init_keys})
            executor.update_parameters(**{(k if k in base else f"{self._EXECUTOR}_{k}"): v for k, v in queue.items()})
            sweep_dir = Path(str(self.config.hydra.sweep.dir))
            sweep_dir.mkdir(parents=True, exist_ok=True)
            params = []
            for idx, overrides in enumerate(job_overrides, start=initial_job_idx):
                log.info(f"\t#{idx} : {' '.join(filter_overrides(overrides))}")
                params.append((list(overrides), "hydra.sweep.dir", idx, f"job_id_for_{idx}", Singleton.get_state()))
            jobs = []
            try:
                with _signals_deferred():
                    jobs = executor.map_array(self, *zip(*params))
                # Every job's outcome, not only those before the first that did not finish.
                return [_outcome(job, overrides, sweep_dir) for job, overrides in zip(jobs, job_overrides)]
            except BaseException:  # the sweep stops or discards the batch: its jobs must not run on
                with _signals_deferred():
                    _cancel(jobs)
                raise

    class QuietJobReturn(JobReturn):
        """Hydra's JobReturn, except that reading a failed job's return_value raises its error without first
        writing "Error executing job with overrides: [...]" to stderr."""

        @property
        def return_value(self) -> Any:
            assert self.status != JobStatus.UNKNOWN, "return_value not yet available"
            if self.status == JobStatus.COMPLETED:
                return self._return_value
            raise self._return_value

        @return_value.setter
        def return_value(self, value: Any) -> None:
            self._return_value = value

    def _outcome(job, overrides: Sequence[str], sweep_dir: Path) -> JobReturn:
        from submitit.core.utils import UncompletedJobError

        try:
            ret = job.results()[0]
            return QuietJobReturn(**{f.name: getattr(ret, f.name) for f in fields(ret)})
        except UncompletedJobError:
            state = job.state
            subdir = next((o.split("=", 1)[1] for o in overrides if o.startswith("hydra.sweep.subdir=")), "")
            where = str(sweep_dir / subdir)
            ret = QuietJobReturn(overrides=list(overrides), working_dir=where, status=JobStatus.FAILED)
            ret.return_value = JobNotFinished(f"SLURM job {job.job_id} ended without a result (state: {state})")
            return ret

    def _cancel(jobs: Sequence) -> None:
        """scancel every job of the batch, in one call (a job that already ended is left as it is)."""
        if not jobs:
            return
        ids = [str(job.job_id) for job in jobs]
        try:
            done = subprocess.run(["scancel", *ids], capture_output=True, text=True, timeout=60, check=False)
        except (OSError, subprocess.TimeoutExpired) as err:
            problem = str(err)
        else:  # a job that already ended (or was purged) is no error to scancel
            problem = " ".join(done.stderr.split()) if done.returncode != 0 else ""
        if problem:
            print(f"could not cancel SLURM jobs {' '.join(ids)}: {problem}", file=sys.stderr, flush=True)
        else:
            log.info(f"cancelled SLURM jobs {' '.join(ids)}")

    @contextmanager
    def _signals_deferred() -> Iterator[None]:
        """Ctrl-C and SIGTERM during the block act at its end, through the handlers they had: sbatch's job ids are
        returned, scancel completes. Python runs handlers in the main thread only; elsewhere the block just runs."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        caught: list[int] = []
        previous = {n: signal.getsignal(n) for n in (signal.SIGINT, signal.SIGTERM)}
        held = {n: h for n, h in previous.items() if h is not None and h != signal.SIG_IGN}
        for number in held:
            signal.signal(number, lambda signum, frame: caught.append(signum))
        try:
            yield
        finally:
            for number, handler in held.items():
                signal.signal(number, handler)
            if caught:
                signal.raise_signal(caught[0])

    @dataclass
    class RetargetSlurmConf(SlurmQueueConf):
        _target_: str = "hydra_plugins.retarget_lab_sweeper.slurm_launcher.RetargetSlurmLauncher"

    ConfigStore.instance().store(
        group="hydra/launcher", name="retarget_slurm", node=RetargetSlurmConf, provider="retarget_lab"
    )
