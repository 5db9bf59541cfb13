# The embedded highway-env world: `sim=default` composes the parts below under `sim.{world,sensors,expert,suites,recorder}`.
# `lad_drive.sim.load_sim_config()` composes the same tree. `schema` (lad_drive/schemas/sim.py) types every key.
defaults:
  - schema
  - world@world
  - sensors@sensors
  - expert@expert
  - suites@suites
  - recorder@recorder
  - _self_
