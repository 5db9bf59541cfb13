# The reproduction study of issue 7 on the EMBEDDED benchmark (highway-env world), not LangAuto.
# `make reproduce` runs this file; `make reproduce QUICK=1` merges quick.yaml over it.
# Every (experiment, seed) is trained with `lad-train experiment=<row> seed=<seed>` on ONE shared dataset,
# then evaluated open loop (`lad-eval openloop`) and closed loop (`lad-eval closed-loop`) on each suite.
defaults:
  - schema     # lad_drive/schemas/reproduce.py: every key and type checked when composed
  - _self_
name: default
tables:
  table3:
    title: "Table 3 — ablation of the decoder and its conditioning (embedded benchmark)"
    rows:   # [experiment name (conf/experiment/), row label]; a list, so a variant replaces it whole
      - [table3_baseline, "Baseline (regression heads, LMDrive recipe)"]
      - [table3_diffusion, "+ Diffusion decoder"]
      - [table3_lat, "+ Diffusion + lateral action p̂"]
      - [table3_ego, "+ Diffusion + ego status"]
      - [table3_lat_ego, "+ Diffusion + lateral + ego (LAD-Drive)"]
      - [table3_lat_long_ego, "+ Diffusion + lateral + longitudinal + ego"]
  table4:
    title: "Table 4 — latent dimension d of the diffusion decoder (embedded benchmark, tiny LLM)"
    rows:
      - [table4_d128, "d = 128"]
      - [table4_d256, "d = 256"]
      - [table4_d512, "d = 512"]
      - [table4_d1024, "d = 1024"]
      - [table4_d4096_bypass, "bypass (raw LLM state; 4096-d at paper size, the tiny LLM's width here)"]
# Rows that are the same model as another row's experiment (identical resolved configs): trained and evaluated once,
# shown in both tables. The tiny model's default decoder is d = 128 with the MLP bottleneck, i.e. table3_lat_ego.
same_as:
  table4_d128: table3_lat_ego
seeds: [1, 2, 3]
suites: [tiny, short]                # closed-loop suites of conf/sim/suites.yaml (long: 500-1000 m, see below)
# Which suites a table's rows drive (absent: every suite). Table 4 drives tiny only, to fit the budget: the closed
# loop is the study's main cost (a short route takes ~30 s of a core, a tiny one ~10 s).
table_suites: {table4: [tiny]}
# Routes driven per suite (null or absent: the whole suite): every route, so rows pair route by route
# (`lad-eval summarize --compare`) and the seeds (= the paper's three evaluation runs) add 8 routes each.
closed_loop_routes: {}
# A cut per route (0.1 s world ticks; null: until the world's LB1.0 timeout). 2000 ticks = 200 s of game time, 1.6x
# what the expert needs on the longest short route (500 m at ~4 m/s): only a stuck or crawling agent is cut, and a
# cut route scores the completion it reached.
closed_loop_max_ticks: 2000
closed_loop_workers: 2               # routes in parallel processes, one thread each (results independent of it)
expert: true                         # the privileged expert on every (suite, seed): the ceiling row of each table
paired_reference: table3_lat_ego     # every row's closed loop against LAD-Drive's, route by route (bootstrap 95 % CI)
openloop_max_batches: null           # null: every validation clip

# One dataset for the whole study: built once by the data experiment, then reused by every run.
data:
  experiment: tiny                   # whose `data` + `pretrain_encoder` stages build the shards, anchors, encoder
  seed: 0                            # generation / packing / anchor seed, fixed across runs and seeds
  overrides: []                      # extra Hydra overrides of the data build (e.g. data.generate.num_routes=24)

# The vision encoder is frozen and shared by every run: cache its tokens once (`lad-data cache-features`) and train
# every run on the feature shards (benchmarks/feature_cache.py; training refuses a cache of other encoder weights).
feature_cache: true

# Hydra overrides added to every `lad-train` call, then per-experiment ones (these win). None: every row trains on
# the embedded default's own recipe (conf/experiment/tiny.yaml: 8 + 16 epochs, the action CE from the first epoch,
# docs/results.md "Why the action head collapsed"); a row's experiment file says what it changes (the baseline:
# LMDrive's recipe without a curriculum).
train_overrides: []
row_overrides: {}

# Multimodal scenario family: crossroads triplets (same scene, instructed left / straight / right).
multimodal:
  enabled: true
  suite: crossroads
  num_routes: 9                      # multiple of 3 (one triplet per scene)
  far_m: 2.0                         # endpoint farther than this from a mode = not on that mode
  hull_tolerance_m: 1.0              # endpoint within this of the modes' convex hull = between the modes
  min_mode_separation_m: 4.0         # score only moments whose mode endpoints are pairwise at least this far apart
  frame_tolerance: 1                 # source frames (0.1 s) between matched frames of the turns of a scene
  route_id_pattern: "^crossroads_(?P<seed>\\d+)_(?P<scene>\\d+)_(?P<turn>[LSR])$"
  max_scenes: null                   # null: every crossroads scene (triplet)

# Counterfactual-intent panel: this row's first-seed checkpoint on the first crossroads frame whose expert action
# is one of prefer_actions (a turn: on the shared approach every instruction looks the same).
counterfactual:
  experiment: table3_lat_ego
  prefer_actions: [LEFT, RIGHT]
  frame: 0                           # clip frame decoded when no clip has a preferred action (then the first clip)

# Where things go (relative paths are under the output root, $LAD_OUTPUT_DIR or ./outputs).
output_subdir: reproduce
results_doc: docs/results.md         # relative to the repository root (or absolute)
figures_subdir: docs/results         # figures written next to results.md (relative to the repo root, or absolute)
calibration_bins: 10
command: "make reproduce"            # what the report prints as the command that produced it
