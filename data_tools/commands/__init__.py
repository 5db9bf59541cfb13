"""One module per `lad-data` subcommand (see data_tools/cli.py)."""
