# CPU-sized LAD-Drive: same architecture as the paper config, small widths, random-initialised LLM.
# Every key is documented in docs/model.md; experiments override them (e.g. model.kind=regression).
defaults:
  - schema                   # lad_drive/schemas/model.py ModelConfig: every key typed
  - vision_encoder: small    # conf/model/vision_encoder/: small (CPU) | lmdrive (memfuser, paper)
  - _self_

name: lad_drive_tiny
kind: diffusion              # diffusion (LAD-Drive) | regression (LMDrive heads, Table 3 rows 1-2)
init_from: null              # LMDrive instruction-finetuned checkpoint: ln_vision, query_tokens, Q-Former and llm_proj
                             # start from it when training starts from scratch (paper §IV-B; paper-sized model only)

qformer:
  hidden_size: 128
  num_layers: 2
  num_heads: 4
  intermediate_size: 256
  cross_attention_frequency: 1
  max_position_embeddings: 64
  num_queries: 4
  dropout: 0.0
  init_std: 0.02
  attn_implementation: sdpa   # sdpa | eager (transformers)

llm:
  source: random             # random (small Llama) | pretrained (folder at llm.path)
  path: ${oc.env:LAD_LLM_PATH,null}
  fetch: null                # `lad-data` subcommand that writes llm.path (smol: smol-llm); run by the llm_weights stage
  frozen: true
  dtype: float32
  attn_implementation: sdpa
  architecture:
    hidden_size: 128
    intermediate_size: 256
    num_hidden_layers: 2
    num_attention_heads: 4
    num_key_value_heads: 4
    rms_norm_eps: 1.0e-5
    max_position_embeddings: 512

tokenizer:
  kind: word                 # word (offline, from the instruction table) | llama (LLM folder)
  max_length: 32
  vocab_size: null           # only read when no tokenizer can be built (meta-device skeletons)
  pad_id: 0

action_decoder:
  hidden_dim: null           # null = LLM width (4096 -> 4096 -> 6 at paper size)
  longitudinal: false        # Table 3 row "+lat+long+ego"
  supervised: auto           # auto: the action CE trains the head only where p̂ conditions the decoder (use_lateral)

regression:
  hidden_dim: null

heading_head:                # not in the paper (docs/model.md, "Heading correction"): δ̂, how far the car is turned from
                             # the expert's heading, from the frame's vision tokens; trained on the yaw augmentation's
                             # windows (needs data.features.augment.yaw), it turns the decoded trajectory by δ̂
  enabled: false
  hidden_dim: 64
  scale_deg: 8.0             # δ is regressed as δ / scale (order 1 for the augmentation's ±4°/±8°)
  max_correction_deg: 15.0   # the turn applied at inference is clamped to ±this
  loss_weight: 1.0
  standardise_eps: 1.0e-5    # of the per-(token, channel) standardisation by the training frames' running statistics

drivable_head:               # not in the paper (docs/model.md, "Drivable area"): the drivable area around the car
                             # (the shards' road_bev grid) read from the frame's vision tokens; at inference a mode
                             # with a waypoint on a cell it calls off-road loses its score
  enabled: false
  hidden_dim: 256            # 64 read the grid less well (road IoU 0.80 / 0.73 against 0.85 / 0.79, §13)
  loss_weight: 1.0
  filter_modes: true         # false: learn the grid, drive the decoder's own choice
  threshold: 0.5             # a cell below this road probability is off-road
  standardise_eps: 1.0e-5

diffusion:
  d_model: 128
  bottleneck: mlp            # mlp (h_LLM -> d) | bypass (raw LLM state, d = LLM width; Table 4 "4096")
  num_layers: 2              # cascade of refinement layers, reused at both denoising steps
  num_heads: 4
  ffn_dim: 256
  dropout: 0.1
  time_hidden: null          # null = d_model
  time_max_period: 10000.0
  confidence_prior: 0.01     # initial sigmoid confidence of every mode
  ego_dim: 3                 # speed, sin dyaw, cos dyaw (contract C2)
  num_modes: 20              # placeholder anchors only; real K comes from anchors.npy
  intent_film: false         # true: z_si also scales/shifts every mode's features (FiLM) after the attention (not in the paper)
  upstream_parity: false     # reproduce the released forward (FFN w/o residual, fixed box, [50, 0] @ 100 steps)
  deterministic: false       # true = zero noise at inference
  inference_seed: 0          # seed of the default generator when predict() gets none
  state_intent:
    use_ego: true
    use_lateral: true
    use_longitudinal: false
    use_target_point: false  # not in the paper (docs/model.md, "Target point"): the route's target point [2] joins c
    target_point_scale_m: 25.0   # its x, y are divided by this (the route nodes lie 7.5-25 m ahead)
    target_point_dropout: 0.0    # training frames whose target point is zeroed, so the decoder must read p̂ too
  anchor_encoder:
    point_embed_dim: 32      # sine features per coordinate per waypoint
    sine_scale: 6.283185307179586
    sine_temperature: 10000.0
  parity_box:                # released normalisation box, LMDrive ego frame (x right, y = -forward)
    low: [-2.5, -11.5]
    high: [0.2, 0.5]
  placeholder_anchors:
    max_speed: 8.0
    max_curvature: 0.1
    box_margin: 1.0
  schedule:
    num_train_timesteps: 1000
    beta_schedule: scaled_linear
    beta_start: 1.0e-4
    beta_end: 0.02
    clip_sample: true
    clip_sample_range: 1.0
    set_alpha_to_one: true
    t_trunc: 50
    parity_scheduler_steps: 100

loss:
  lambda_wp: 8.0
  lambda_cls: 10.0
  focal: false
  focal_gamma: 2.0
  focal_alpha: 0.25
  regression_lambda_wp: 1.0
  regression_lambda_end: 0.2
  cls_reduction: mean        # mean over frames x anchors (released code) | sum_anchors (the paper's Σ_i, K x larger)
  belief_teacher_forcing: 0.0  # share of training frames whose decoder is conditioned on the one-hot label, not p̂
