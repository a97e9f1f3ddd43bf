#!/bin/bash
# One training run on a Slurm allocation: the coordinator on the first node (with local workers), one
# gprl-worker per other node using all its cores. Submit with: sbatch --nodes=8 gprl-train.sbatch CartPole-v1
#SBATCH --job-name=gprl
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --time=04:00:00
set -euo pipefail

ENV_ID=${1:-CartPole-v1}
PORT=${GPRL_PORT:-50051}
RUN_DIR=${GPRL_RUN_DIR:-$PWD/runs/$ENV_ID-$SLURM_JOB_ID}
TOKEN_FILE=$RUN_DIR.token
mkdir -p "$(dirname "$RUN_DIR")"
umask 077
head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > "$TOKEN_FILE"

COORD_HOST=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
# The coordinator: Slurm forwards SIGTERM at the time limit, and gprl checkpoints so that
#   gprl train --resume "$RUN_DIR" --listen 0.0.0.0:$PORT
# continues the run in a later job.
srun --nodes=1 --ntasks=1 -w "$COORD_HOST" \
    gprl train --env "$ENV_ID" --out "$RUN_DIR" --listen "0.0.0.0:$PORT" --token-file "$TOKEN_FILE" &
COORD=$!

if [ "$SLURM_JOB_NUM_NODES" -gt 1 ]; then
    srun --nodes=$((SLURM_JOB_NUM_NODES - 1)) --ntasks=$((SLURM_JOB_NUM_NODES - 1)) -x "$COORD_HOST" \
        gprl-worker --coordinator "http://$COORD_HOST:$PORT" --token-file "$TOKEN_FILE" --reconnect-timeout 120 &
fi
wait "$COORD"
