"""Instruction-aware Q-Former (transformers' InstructBLIP Q-Former): 4 learned queries per frame read the frame's
vision tokens through cross-attention while attending to the instruction tokens, then project to the LLM width."""

from __future__ import annotations

import torch
from torch import nn
from transformers import InstructBlipQFormerConfig, InstructBlipQFormerModel


class InstructionQFormer(nn.Module):
    def __init__(self, cfg, vision_dim: int, llm_hidden: int, vocab_size: int, pad_token_id: int):
        super().__init__()
        config = InstructBlipQFormerConfig(
            vocab_size=vocab_size,
            hidden_size=int(cfg.hidden_size),
            num_hidden_layers=int(cfg.num_layers),
            num_attention_heads=int(cfg.num_heads),
            intermediate_size=int(cfg.intermediate_size),
            hidden_dropout_prob=float(cfg.dropout),
            attention_probs_dropout_prob=float(cfg.dropout),
            max_position_embeddings=int(cfg.max_position_embeddings),
            cross_attention_frequency=int(cfg.cross_attention_frequency),
            encoder_hidden_size=vision_dim,
            pad_token_id=pad_token_id,
            # absent from the model config of checkpoints saved before the key: transformers' default, sdpa
            attn_implementation=str(cfg.get("attn_implementation", "sdpa")),
        )
        self.num_queries = int(cfg.num_queries)
        self.ln_vision = nn.LayerNorm(vision_dim)
        self.qformer = InstructBlipQFormerModel(config)
        self.query_tokens = nn.Parameter(torch.randn(1, self.num_queries, config.hidden_size) * float(cfg.init_std))
        self.llm_proj = nn.Linear(config.hidden_size, llm_hidden)

    def forward(self, vision_tokens: torch.Tensor, instruction_ids: torch.Tensor,
                instruction_mask: torch.Tensor) -> torch.Tensor:
        """Per-frame ``vision_tokens`` [F, N, C] and that frame's instruction [F, L] → LLM tokens [F, Q, H]."""
        frames = vision_tokens.shape[0]
        queries = self.query_tokens.expand(frames, -1, -1)
        query_mask = torch.ones(frames, self.num_queries, dtype=torch.long, device=vision_tokens.device)
        out = self.qformer(
            input_ids=instruction_ids,
            attention_mask=torch.cat([query_mask, instruction_mask.long()], dim=1),
            query_embeds=queries,
            encoder_hidden_states=self.ln_vision(vision_tokens),
        ).last_hidden_state
        return self.llm_proj(out[:, : self.num_queries])
