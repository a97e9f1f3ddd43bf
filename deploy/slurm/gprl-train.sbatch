#!/bin/bash
# One training run on a Slurm allocation: the coordinator on the first node (with in-process workers on its cores),
# one gprl-worker per other node using all its cores. Submit with: sbatch --nodes=8 gprl-train.sbatch CartPole-v1
#
# Wall time: five minutes before the limit Slurm signals this script (--signal=B:USR1@300), which stops the
# coordinator with SIGTERM (it keeps the last generation's checkpoint) and requeues the job (--requeue): the
# requeued job has the same job id, so the same run directory, and resumes the checkpoint, to the same result as an
# uninterrupted run. Where requeueing is not allowed, run with GPRL_REQUEUE=0 and resubmit with the run directory:
#   GPRL_RUN_DIR=$PWD/runs/CartPole-v1-1234 sbatch gprl-train.sbatch CartPole-v1
# Workers on other nodes, other partitions or later: gprl-train-hetjob.sbatch (one heterogeneous job) or
# gprl-workers.sbatch (a job array that joins this run through the address file it writes).
#SBATCH --job-name=gprl
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --time=04:00:00
#SBATCH --signal=B:USR1@300
#SBATCH --requeue
#SBATCH --open-mode=append
set -euo pipefail

# --- shared by the gprl sbatch scripts (tests/tests/deploy.rs keeps the copies identical) ---
# sbatch runs a spooled copy of the script, so a helper file beside it could not be found: each script carries
# these functions itself.

# gprl_token FILE: creates the run's token once; a requeued or resubmitted job, and a worker array, reuse it.
gprl_token() {
    if [ ! -s "$1" ]; then
        (umask 077 && head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > "$1")
    fi
}

# gprl_finished RUN_DIR: true once the run wrote its final outputs (after the last generation and the final test;
# a run stopped before them is resumed).
gprl_finished() {
    local f
    for f in front.json policy.json run.json pareto.svg; do
        [ -f "$1/$f" ] || return 1
    done
}

# gprl_run_args ENV_ID RUN_DIR: sets GPRL_RUN_ARGS to the `gprl train` flags that start the run (with the config
# file GPRL_CONFIG, if set), or that resume it when RUN_DIR already holds its checkpoint (a requeued job, or one
# resubmitted with the same GPRL_RUN_DIR): the checkpoint holds the environment and the config then.
gprl_run_args() {
    if [ -f "$2/checkpoint.json" ]; then
        echo "gprl: resuming $2 from its checkpoint (restart ${SLURM_RESTART_COUNT:-0})" >&2
        GPRL_RUN_ARGS=(--resume "$2")
    else
        GPRL_RUN_ARGS=(--env "$1" --out "$2")
        if [ -n "${GPRL_CONFIG:-}" ]; then
            GPRL_RUN_ARGS+=(--config "$GPRL_CONFIG")
        fi
    fi
}

# gprl_wait_coordinator PID RUN_DIR: waits for the coordinator's srun. When Slurm signals the batch shell before
# the time limit (#SBATCH --signal=B:USR1@SECONDS), it sends the coordinator SIGTERM (srun passes it on to the
# task): gprl abandons the batch in flight, keeps the checkpoint of the last whole generation, tells the workers to
# exit and exits non-zero. If the run is not finished then, the job is requeued (#SBATCH --requeue; the same job
# id, so the same run directory) and its next start resumes; with GPRL_REQUEUE=0 it says how to resubmit instead.
# Returns the coordinator's exit status.
gprl_wait_coordinator() {
    local pid=$1 run_dir=$2 status=0
    GPRL_TIME_UP=0
    # shellcheck disable=SC2064 # the PID is expanded now, on purpose
    trap "GPRL_TIME_UP=1; echo 'gprl: time limit near: checkpointing' >&2; kill -TERM $pid 2>/dev/null || true" USR1
    # A trapped signal ends `wait` early (status > 128) while the step still runs: wait again until it is gone.
    while :; do
        wait "$pid" && status=0 || status=$?
        kill -0 "$pid" 2>/dev/null || break
    done
    trap - USR1
    if [ "$GPRL_TIME_UP" = 1 ] && ! gprl_finished "$run_dir"; then
        if [ "${GPRL_REQUEUE:-1}" = 1 ]; then
            echo "gprl: requeueing job $SLURM_JOB_ID; it resumes $run_dir" >&2
            scontrol requeue "$SLURM_JOB_ID"
        else
            echo "gprl: continue with: GPRL_RUN_DIR=$run_dir sbatch ... (the same script and environment)" >&2
        fi
    fi
    return "$status"
}
# --- end of the shared functions ---

ENV_ID=${1:-CartPole-v1}
PORT=${GPRL_PORT:-50051}
RUN_DIR=${GPRL_RUN_DIR:-$PWD/runs/$ENV_ID-$SLURM_JOB_ID}
TOKEN_FILE=$RUN_DIR.token
mkdir -p "$(dirname "$RUN_DIR")"
gprl_token "$TOKEN_FILE"
gprl_run_args "$ENV_ID" "$RUN_DIR"

COORD_HOST=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
# Where worker arrays (gprl-workers.sbatch) find this run; rewritten by every start, since a requeued job may land
# on another node.
echo "http://$COORD_HOST:$PORT" > "$RUN_DIR.address"
srun --nodes=1 --ntasks=1 -w "$COORD_HOST" \
    gprl train "${GPRL_RUN_ARGS[@]}" --listen "0.0.0.0:$PORT" --token-file "$TOKEN_FILE" &
COORD=$!

if [ "$SLURM_JOB_NUM_NODES" -gt 1 ]; then
    srun --nodes=$((SLURM_JOB_NUM_NODES - 1)) --ntasks=$((SLURM_JOB_NUM_NODES - 1)) -x "$COORD_HOST" \
        gprl-worker --coordinator "http://$COORD_HOST:$PORT" --token-file "$TOKEN_FILE" --reconnect-timeout 120 &
fi
gprl_wait_coordinator "$COORD" "$RUN_DIR"
