"""Model components as plain nn.Modules: vision encoder, Q-Former, LLM wrapper, heads, diffusion decoder."""
