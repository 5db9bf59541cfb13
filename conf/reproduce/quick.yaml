# QUICK=1: a smoke-sized study (one seed, three Table-3 rows, two Table-4 rows, short schedules, one suite)
# that finishes in about 15 minutes on 2 cores. Merged over default.yaml; its numbers are not the study's.
name: quick
tables:
  table3:
    rows:
      - [table3_baseline, "Baseline (regression heads, LMDrive recipe)"]
      - [table3_diffusion, "+ Diffusion decoder"]
      - [table3_lat_ego, "+ Diffusion + lateral + ego (LAD-Drive)"]
  table4:
    rows:
      - [table4_d128, "d = 128"]
      - [table4_d4096_bypass, "bypass (raw LLM state)"]
seeds: [1]
suites: [tiny]
closed_loop_routes: {tiny: 1}
closed_loop_max_ticks: 600          # 60 s of game time: a 2-epoch model may crawl
openloop_max_batches: 4
data:
  overrides: [data.generate.num_routes=8, pretrain.epochs=1]
train_overrides:
  - trainer.max_epochs=2
  - "training.curriculum.stages=[{name:spatial_grounding,start_epoch:0,lambda_action:0.0},{name:semantic_alignment,start_epoch:1,lambda_action:1.0}]"
row_overrides:
  table3_baseline:
    - "training.curriculum.stages=[{name:regression,start_epoch:0,lambda_action:0.0}]"
multimodal:
  num_routes: 3
  max_scenes: 1
command: "make reproduce QUICK=1"
# Its own study folder and page: the run names are the full study's, the schedules are not, so sharing the folder
# would make one study skip the other's "finished" steps (and overwrite docs/results.md).
output_subdir: reproduce_quick
results_doc: outputs/reproduce_quick/results.md
figures_subdir: outputs/reproduce_quick/figures
