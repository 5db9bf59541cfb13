# The embedded highway-env world: `sim=default` composes the parts below under `sim.{world,sensors,expert,suites,recorder}`.
# Outside a Hydra app, `lad_drive.sim.load_sim_config()` builds the same tree.
defaults:
  - world@world
  - sensors@sensors
  - expert@expert
  - suites@suites
  - recorder@recorder
  - _self_
