_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.run_dir}
accelerator: cpu
devices: 1
num_nodes: 1
strategy: auto
precision: ${lad_cpu_precision:}   # bf16-mixed where the CPU has native bf16 (AMX: ~2x faster), else 32-true (bf16 emulated: ~6x slower)
max_epochs: 6
max_steps: -1
gradient_clip_val: 0.3
gradient_clip_algorithm: norm
accumulate_grad_batches: 1
log_every_n_steps: 5
check_val_every_n_epoch: 1
num_sanity_val_steps: 0
deterministic: false
enable_progress_bar: true
enable_model_summary: true
# The data module rebuilds its loaders every epoch with (seed, epoch)-derived shard sampling, so a run resumed
# from last.ckpt sees exactly the batches of an uninterrupted one.
reload_dataloaders_every_n_epochs: 1
use_distributed_sampler: false   # webdataset splits shards by rank/worker itself
