"""Console entry points: `lad-train` (Hydra) and `lad-eval` (subcommands)."""
