csv:
  # Lightning's CSVLogger deletes an existing metrics.csv on every resume into this fixed folder; this subclass
  # appends to it instead, so stage 2, a `ckpt_path=` resume and a requeued job keep the earlier rows.
  _target_: lad_drive.training.tracking.AppendingCSVLogger
  save_dir: ${paths.run_dir}
  name: csv
  version: ""
