"""One module per `lad-eval` subcommand (see lad_drive/cli/evaluate.py)."""
