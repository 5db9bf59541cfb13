# SLURM: Lightning reads the SLURM environment; the launcher derives --nodes / --ntasks-per-node from
# num_nodes / devices (see scripts/slurm/train.sbatch and `make train TRAINER=slurm`).
defaults:
  - ddp
  - _self_
plugins:
  - _target_: lightning.pytorch.plugins.environments.SLURMEnvironment
    auto_requeue: true
    requeue_signal:
      _target_: signal.Signals
      _args_: [10]   # SIGUSR1, matches --signal=SIGUSR1@90
