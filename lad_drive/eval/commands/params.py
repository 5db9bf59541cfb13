"""`lad-eval params EXP`: parameter count per component of an experiment's model, as JSON.

Paper-sized modules are built on the ``meta`` device (no weights, no downloads), so the 7B configuration is
counted on any machine. ``action_plus_diffusion_decoder`` is the paper's 32.13M figure at d = 512.
"""

from __future__ import annotations

import json


def add_arguments(parser) -> None:
    parser.add_argument("experiment", help="experiment name (conf/experiment/EXP.yaml), e.g. paper or tiny")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. model.diffusion.d_model=128")


def run(args) -> int:
    from lad_drive.config import compose, experiment_names
    from lad_drive.errors import CommandError
    from lad_drive.models.parameter_counts import component_counts

    if args.experiment not in experiment_names():
        raise CommandError(f"unknown experiment {args.experiment!r}; choose from {', '.join(experiment_names())}")
    try:
        cfg = compose([f"experiment={args.experiment}", *args.overrides])
    except Exception as exc:  # Hydra's override errors carry a readable message
        raise CommandError(f"bad override: {exc}") from exc
    result = {"experiment": args.experiment, **component_counts(cfg.model)}
    print(json.dumps(result, indent=2))
    return 0
