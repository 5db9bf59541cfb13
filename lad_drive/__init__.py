"""LAD-Drive: language-conditioned end-to-end driving with an action-aware truncated diffusion decoder."""

__version__ = "0.1.0"
