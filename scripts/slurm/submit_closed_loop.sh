#!/usr/bin/env bash
# Closed loop on a cluster: one SLURM array task per route part, then one merge job (afterok) that writes
# OUT_DIR/<suite>_seed<S>.json, the file a single `lad-eval closed-loop` run writes (docs/closed_loop.md).
#
#   scripts/slurm/submit_closed_loop.sh CKPT SUITE SEED NUM_TASKS OUT_DIR [KEY=VALUE agent overrides ...]
#
# Cluster specifics come from the environment: SLURM_PARTITION, SLURM_ACCOUNT, SLURM_TIME (default 04:00:00),
# SLURM_MEM (default 16G), SLURM_CPUS_PER_TASK (default 2), SLURM_EXTRA (extra "#SBATCH ..." lines).
# DRY_RUN=1 prints the array script and the merge command instead of submitting them.
set -euo pipefail
if [[ $# -lt 5 ]]; then
  echo "usage: $0 CKPT SUITE SEED NUM_TASKS OUT_DIR [KEY=VALUE ...]" >&2
  exit 2
fi
CKPT="$1"; SUITE="$2"; SEED="$3"; NUM_TASKS="$4"; OUT_DIR="$5"; shift 5
[[ "$NUM_TASKS" =~ ^[1-9][0-9]*$ ]] || { echo "submit_closed_loop.sh: NUM_TASKS must be a positive integer, got '$NUM_TASKS'" >&2; exit 2; }
REPO_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PYTHON="${PYTHON:-$REPO_DIR/.venv/bin/python}"
TEMPLATE="$REPO_DIR/scripts/slurm/closed_loop.sbatch.template"
PART_DIR="$OUT_DIR/parts/${SUITE}_seed${SEED}"
LOG_DIR="${LAD_OUTPUT_DIR:-$REPO_DIR/outputs}/slurm"
EXTRA="${SLURM_EXTRA:-}"
[[ -n "${SLURM_PARTITION:-}" ]] && EXTRA+=$'\n'"#SBATCH --partition=$SLURM_PARTITION"
[[ -n "${SLURM_ACCOUNT:-}" ]] && EXTRA+=$'\n'"#SBATCH --account=$SLURM_ACCOUNT"
quoted=""
for o in "$@"; do quoted+=" $(printf '%q' "$o")"; done
script="$(sed -e "s|@JOB_NAME@|lad-cl-${SUITE}-s${SEED}|g" -e "s|@LAST_TASK@|$((NUM_TASKS - 1))|g" \
  -e "s|@NUM_TASKS@|$NUM_TASKS|g" -e "s|@CPUS_PER_TASK@|${SLURM_CPUS_PER_TASK:-2}|g" -e "s|@MEM@|${SLURM_MEM:-16G}|g" \
  -e "s|@TIME@|${SLURM_TIME:-04:00:00}|g" -e "s|@LOG_DIR@|$LOG_DIR|g" -e "s|@REPO_DIR@|$REPO_DIR|g" \
  -e "s|@PYTHON@|$PYTHON|g" -e "s|@CKPT@|$(printf '%q' "$CKPT")|g" -e "s|@SUITE@|$SUITE|g" -e "s|@SEED@|$SEED|g" \
  -e "s|@PART_DIR@|$PART_DIR|g" -e "s|@OVERRIDES@|${quoted# }|g" "$TEMPLATE")"
script="${script/@EXTRA_SBATCH@/$EXTRA}"
parts=""
for ((i = 0; i < NUM_TASKS; i++)); do parts+=" $PART_DIR/part$i.json"; done
merge="$PYTHON -m lad_drive.cli.evaluate merge-parts${parts} --out $OUT_DIR/${SUITE}_seed${SEED}.json"

if [[ "${DRY_RUN:-0}" == "1" ]]; then
  printf '%s\n' "$script"
  echo "# after the array (afterok): $merge"
  exit 0
fi
command -v sbatch >/dev/null || { echo "submit_closed_loop.sh: sbatch not found (run on a SLURM login node, or DRY_RUN=1)" >&2; exit 2; }
mkdir -p "$PART_DIR" "$LOG_DIR"
job="$(printf '%s\n' "$script" | sbatch --parsable)"
sbatch --parsable --dependency="afterok:${job%%;*}" --job-name="lad-cl-merge-${SUITE}-s${SEED}" \
  --output="$LOG_DIR/%x-%j.out" --wrap="$merge"
