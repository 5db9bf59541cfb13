# @package _global_
# The embedded default (experiment tiny: same data, encoder, feature cache, curriculum and evaluation) with a real
# pretrained LLM: model=smol (SmolLM2-135M-Instruct, frozen, its own tokenizer). The llm_weights stage fetches and
# converts the weights on first use (`lad-data smol-llm`); later runs find the folder up to date. Cost and results
# against tiny: docs/results.md, "A real pretrained LLM".
defaults:
  - tiny
  - override /model: smol
experiment_name: smol
pipeline:
  stages: [llm_weights, data, pretrain_encoder, cache_features, stage1, stage2, openloop, intent, closed_loop, expert,
           summary]
model:
  llm:
    frozen: true            # tiny unfreezes its random LLM; a pretrained one stays frozen, as in the paper
