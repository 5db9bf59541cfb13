#!/usr/bin/env bash
# `make train EXP=paper TRAINER=slurm [ARGS="..."]` calls this: render train.sbatch.template and sbatch it.
#
# The node/GPU counts are read from the composed config (trainer.num_nodes, trainer.devices; e.g. LAD_NUM_NODES and
# LAD_DEVICES for trainer=ddp), so #SBATCH --nodes / --ntasks-per-node always match what Lightning expects.
# Cluster specifics come from the environment: SLURM_PARTITION, SLURM_ACCOUNT, SLURM_TIME (default 48:00:00),
# SLURM_MEM (default 300G), SLURM_CPUS_PER_TASK (default 6), SLURM_EXTRA (extra "#SBATCH ..." lines).
# DRY_RUN=1 prints the rendered script instead of submitting it.
set -euo pipefail
REPO_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PYTHON="${PYTHON:-$REPO_DIR/.venv/bin/python}"
TEMPLATE="$REPO_DIR/scripts/slurm/train.sbatch.template"
OVERRIDES=("$@" "trainer=slurm")

# Read num_nodes / devices / run name from the config the job will use.
read -r NUM_NODES DEVICES RUN_NAME < <("$PYTHON" - "${OVERRIDES[@]}" <<'PY'
import sys
from lad_drive.config import compose
cfg = compose(sys.argv[1:])
print(int(cfg.trainer.num_nodes), int(cfg.trainer.devices), cfg.run_name)
PY
)
LOG_DIR="${LAD_OUTPUT_DIR:-$REPO_DIR/outputs}/slurm"
mkdir -p "$LOG_DIR"
EXTRA="${SLURM_EXTRA:-}"
[[ -n "${SLURM_PARTITION:-}" ]] && EXTRA+=$'\n'"#SBATCH --partition=$SLURM_PARTITION"
[[ -n "${SLURM_ACCOUNT:-}" ]] && EXTRA+=$'\n'"#SBATCH --account=$SLURM_ACCOUNT"

quoted=""
for o in "${OVERRIDES[@]}"; do quoted+=" $(printf '%q' "$o")"; done
script="$(sed -e "s|@JOB_NAME@|lad-${RUN_NAME}|g" -e "s|@NUM_NODES@|$NUM_NODES|g" -e "s|@DEVICES@|$DEVICES|g" \
  -e "s|@CPUS_PER_TASK@|${SLURM_CPUS_PER_TASK:-6}|g" -e "s|@MEM@|${SLURM_MEM:-300G}|g" \
  -e "s|@TIME@|${SLURM_TIME:-48:00:00}|g" -e "s|@LOG_DIR@|$LOG_DIR|g" -e "s|@REPO_DIR@|$REPO_DIR|g" \
  -e "s|@RUN_NAME@|$RUN_NAME|g" -e "s|@PYTHON@|$PYTHON|g" -e "s|@OVERRIDES@|${quoted# }|g" "$TEMPLATE")"
script="${script/@EXTRA_SBATCH@/$EXTRA}"

if [[ "${DRY_RUN:-0}" == "1" ]]; then
  printf '%s\n' "$script"
  exit 0
fi
command -v sbatch >/dev/null || { echo "submit.sh: sbatch not found (run on a SLURM login node, or DRY_RUN=1)" >&2; exit 2; }
printf '%s\n' "$script" | sbatch
