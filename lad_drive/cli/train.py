"""`lad-train`: compose the Hydra config and run the configured pipeline stages.

Examples::

    lad-train experiment=tiny                      # the embedded default (what `make train` runs)
    lad-train experiment=paper trainer=ddp         # paper scale; needs LAD_LLM_PATH etc. (see README)
    lad-train -m experiment=table3_diffusion,table3_lat_ego seed=1,2,3   # multirun sweep
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from lad_drive.config import CONF_DIR  # importing lad_drive.config also registers the resolvers
from lad_drive.errors import CommandError, ConfigError


# An absolute path: a relative one would be resolved inside the installed package, where conf/ is not.
@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="train")
def _hydra_main(cfg: DictConfig) -> float | None:
    from lad_drive.pipeline import run_pipeline

    # Hydra reports exceptions of the task function itself with a traceback and exit 1; a user error
    # (a missing file, a bad key) is one line and exit 2, as in lad-data and lad-eval.
    try:
        return run_pipeline(cfg)
    except (ConfigError, CommandError) as exc:
        print(f"lad-train: error: {exc}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    from lad_drive import schemas

    schemas.register()  # conf/train.yaml and its groups extend the schemas: they must be in the store first
    _hydra_main()


if __name__ == "__main__":  # pragma: no cover
    main()
