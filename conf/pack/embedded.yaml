# CPU default: small crops of the embedded world's small raw views (e.g. 200x150 per view) and the fixed shard
# counts conf/data/embedded.yaml reads (train-{000000..000003}, val-{000000..000001}). Merged over default.yaml.
jpeg_quality: 85
cameras:
  front_resize: [85, 64]
  front_crop: 64
  side_resize: [43, 32]
  side_crop: 32
  center_fraction: 0.16
  center_size: 32
split:
  # A third of LMDrive's weathers (12, 13 and 20 are its own validation set): the embedded data set is small, and a
  # validation set of ~15 clips cannot tell 0.8 from 0.9 accuracy.
  val_weathers: [2, 6, 9, 12, 13, 16, 20]
shards:
  clips_per_shard: 64
  num_shards:
    train: 4
    val: 2
