#!/usr/bin/env bash
# The sweeper as a SLURM job (docs/cluster.md, "The sweeper as a job"): submit with
#
#     sbatch [sbatch options] scripts/sweep_job.sh [retarget-lab arguments]
#     e.g. sbatch --time=12:00:00 scripts/sweep_job.sh -m +sweeps=ann_search hydra.sweeper.storage=/shared/rl.journal
#
# It runs `retarget-lab ARGS hydra/launcher=slurm` (unless ARGS name a launcher) in this job; the sweeper submits
# its trials as jobs tied to this one (hydra_plugins/retarget_lab_sweeper/slurm_launcher.py): named like this
# job, which renames itself `rl-sweep-<its job id>`, and each cancelling itself once this job has ended. So
#
#     scancel --name=rl-sweep-<job id>
#
# ends exactly this sweep (the sweeper and its trial jobs, nobody else's, none of your other sweeps'), and a
# sweeper that dies any way (SIGKILL, its node, its time limit) leaves nothing running: this script cancels the
# trial jobs when the sweeper exits, and a job it cannot reach any more cancels itself (the watchdog, every
# $RETARGET_LAB_SWEEP_WATCH_S seconds, default 30).
#
# The job needs the project installed where it runs: activate its virtual environment before `sbatch` (sbatch
# exports your environment by default) or in a line below.
#SBATCH --job-name=rl-sweep
#SBATCH --cpus-per-task=1
#SBATCH --output=rl-sweep-%j.out
set -u

if [ -z "${SLURM_JOB_ID:-}" ]; then
    echo "error: scripts/sweep_job.sh: run it with sbatch (it is the sweeper's SLURM job)" >&2
    exit 2
fi
name="rl-sweep-$SLURM_JOB_ID"
export RETARGET_LAB_SWEEP_JOB="$SLURM_JOB_ID"
scontrol update jobid="$SLURM_JOB_ID" jobname="$name" \
    || echo "warning: scripts/sweep_job.sh: cannot rename job $SLURM_JOB_ID to $name; cancel it with scancel $SLURM_JOB_ID" >&2

trials() {  # this sweep's trial jobs (array job ids), not this job
    squeue -h -n "$name" -t PD,CF,R,S -o %A 2>/dev/null | sort -u | grep -vx "$SLURM_JOB_ID"
}
cancel_trials() {
    local ids
    ids="$(trials)"
    if [ -n "$ids" ]; then
        # shellcheck disable=SC2086 - one id per word
        scancel $ids && echo "scripts/sweep_job.sh: cancelled the trial jobs $(echo $ids) of $name" >&2
    fi
}

launcher=(hydra/launcher=slurm)
for arg in "$@"; do
    case "$arg" in hydra/launcher=*) launcher=() ;; esac
done

echo "scripts/sweep_job.sh: sweep $name; end it with: scancel --name=$name" >&2
retarget-lab "$@" "${launcher[@]}" &
sweeper=$!
# scancel of this job: SLURM signals the sweeper too, which cancels the jobs it waits for; this trap makes sure.
trap 'kill -TERM "$sweeper" 2>/dev/null; wait "$sweeper"; cancel_trials; exit 143' TERM INT
wait "$sweeper"
status=$?
if [ "$status" -le 128 ]; then
    # It returned: every job it waited for has written its result, though SLURM may list it as running a
    # moment longer. Let those end as they would (not CANCELLED) before cancelling anything left.
    for _ in $(seq 30); do [ -z "$(trials)" ] && break; sleep 1; done
fi
cancel_trials  # a sweeper killed with SIGKILL (or the OOM killer) cancelled nothing
exit "$status"
