# Run directory keyed on run_name (see train.yaml), so DDP processes and SLURM requeues share it.
run:
  dir: ${paths.run_dir}
sweep:
  dir: ${paths.output_dir}/multirun/${experiment_name}
  subdir: ${hydra.job.num}
job:
  chdir: false
output_subdir: hydra   # resolved config lands in ${paths.run_dir}/hydra/config.yaml
# Third-party log lines (Lightning's "GPU available", ...) once on the console, from their own handler: Hydra's
# console handler on the root logger printed each a second time. Everything still lands in the run's train.log.
job_logging:
  root:
    handlers: [file]
