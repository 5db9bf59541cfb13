"""One DAgger round's data (docs/results.md §19): the training-split routes of a seed driven by a trained agent,
the expert taking over for a few seconds wherever the car is a little off its route, written next to hard links
of the round before's routes (the aggregate the next round trains on).

    python scripts/on_policy_round.py RUN/checkpoints/last.ckpt --base DATA/embedded/routes --out AGG1 --seed S

then train on it with the base run's encoder: ``lad-train experiment=tiny seed=S data.source_dir=AGG1
pretrain.output=ENCODER model.vision_encoder.checkpoint=ENCODER
'pipeline.stages=[data,cache_features,stage1,stage2,openloop,intent,summary]'`` (AGG1 holds the base routes'
fingerprint stamp, so the data stage does not drive them again). Round two drives that run's checkpoint with
``--base AGG1 --out AGG2 --index-offset 2000`` and trains on AGG2 the same way (the recipe of §19).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from omegaconf import OmegaConf

    from lad_drive.config import CONF_DIR
    from lad_drive.eval.on_policy import collect_on_policy, describe_round, training_routes
    from lad_drive.sim.config import load_sim_config

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("--base", required=True, help="the dataset root to aggregate on (hard-linked into --out)")
    p.add_argument("--out", required=True, help="the aggregate root to write (must not exist)")
    p.add_argument("--seed", type=int, required=True, help="the training seed (its `train` suite routes)")
    p.add_argument("--routes", type=int, default=80, help="data.generate.num_routes of the base data")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--index-offset", type=int, default=1000,
                   help="route folders are named index + this (round two over round one's aggregate: 2000)")
    p.add_argument("--trigger-m", type=float, default=0.8, help="takeover when the car is this far off its route (m)")
    p.add_argument("--trigger-deg", type=float, default=20.0, help="... or this far off the route's heading (deg)")
    p.add_argument("--expert-s", type=float, nargs=2, default=[3.0, 5.0], help="expert stretch length range (s)")
    p.add_argument("--start-after-s", type=float, default=1.0, help="the expert drives the route's first seconds")
    p.add_argument("--search-window-m", type=float, default=25.0, help="route projection search window (m)")
    a = p.parse_args(argv)
    cfg = load_sim_config()
    split = OmegaConf.load(CONF_DIR / "pack" / "embedded.yaml").split
    specs = training_routes(cfg, "train", a.seed, a.routes, split.val_weathers, split.get("val_towns"))
    schedule = {"expert_s": a.expert_s, "start_after_s": a.start_after_s, "trigger_m": a.trigger_m,
                "trigger_deg": a.trigger_deg, "search_window_m": a.search_window_m}
    results = collect_on_policy(a.checkpoint, Path(a.out), specs, cfg, schedule, a.seed, index_offset=a.index_offset,
                                base=Path(a.base), workers=a.workers)
    print(describe_round(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
