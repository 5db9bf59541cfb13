# Fully sharded data parallel for LLMs larger than one GPU's memory (frozen LLM + trainable heads).
defaults:
  - ddp
  - _self_
strategy:
  _target_: lightning.pytorch.strategies.FSDPStrategy
  sharding_strategy: FULL_SHARD
  state_dict_type: full
  cpu_offload: false
  # Wrap each transformer decoder layer; resolved in lad_drive.training.strategies from the model config.
  auto_wrap_policy: null
  activation_checkpointing_policy: null
