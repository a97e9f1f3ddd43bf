#!/bin/bash
# Workers for a run that is already going (or queued): a job array, one worker per task and node, that joins the
# run of gprl-train.sbatch or gprl-train-hetjob.sbatch through the address and token files that job writes beside
# its run directory. Submit as many as there are free nodes, whenever they are free:
#   sbatch --array=0-31 gprl-workers.sbatch "$PWD/runs/CartPole-v1-1234"
# GPRL_PY=1 starts Python workers instead (GPRL_PY_WORKER: the gprl-py-worker to run).
# A worker exits 0 when the coordinator ends the run or stops it at its time limit; while the run is not finished
# the task starts it again (reading the address anew, since a requeued coordinator may be on another node), so
# the array outlives a coordinator's requeue, within its own time limit.
#SBATCH --job-name=gprl-workers
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --exclusive
#SBATCH --time=04:00:00
#SBATCH --open-mode=append
set -euo pipefail

# The same test as the train scripts' (tests/tests/deploy.rs keeps the definitions identical).
# gprl_finished RUN_DIR: true once the run wrote its final outputs (after the last generation and the final test;
# a run stopped before them is resumed).
gprl_finished() {
    local f
    for f in front.json policy.json run.json pareto.svg; do
        [ -f "$1/$f" ] || return 1
    done
}

RUN_DIR=${1:?usage: sbatch --array=0-N gprl-workers.sbatch RUN_DIR}
ADDRESS_FILE=$RUN_DIR.address
TOKEN_FILE=$RUN_DIR.token
ATTEMPTS=${GPRL_WORKER_ATTEMPTS:-20}

for attempt in $(seq 1 "$ATTEMPTS"); do
    if gprl_finished "$RUN_DIR"; then
        echo "gprl-workers: $RUN_DIR is finished" >&2
        exit 0
    fi
    if [ ! -s "$ADDRESS_FILE" ] || [ ! -s "$TOKEN_FILE" ]; then
        echo "gprl-workers: waiting for the coordinator's $ADDRESS_FILE (attempt $attempt of $ATTEMPTS)" >&2
        sleep 30
        continue
    fi
    address=$(cat "$ADDRESS_FILE")
    if [ "${GPRL_PY:-0}" = 1 ]; then
        srun "${GPRL_PY_WORKER:-gprl-py-worker}" --coordinator "$address" --procs "${SLURM_CPUS_ON_NODE:-1}" \
            --token-file "$TOKEN_FILE" --reconnect-timeout 300 || sleep 10
    else
        srun gprl-worker --coordinator "$address" --token-file "$TOKEN_FILE" --reconnect-timeout 300 || sleep 10
    fi
done
echo "gprl-workers: giving up after $ATTEMPTS attempts; $RUN_DIR is not finished" >&2
exit 1
