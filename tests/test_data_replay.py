"""Decoded-once replay of training batches (``pretrain.decoded_passes``, lad_drive/data/replay.py).

Encoder pretraining on a CPU spent its epochs decoding JPEGs; the replay decodes ``passes`` training epochs of the
clip data module once and then serves every decoded batch exactly once per epoch, in an order seeded by the epoch
(so a resumed run replays the same batches), while validation still streams the full val split.
"""

from __future__ import annotations

import pytest
from test_training_datamodule import data_cfg, write_split
from test_training_features import word_tokenizer

from lad_drive.data.datamodule import ClipDataModule
from lad_drive.data.replay import DecodedReplay
from lad_drive.errors import ConfigError


@pytest.fixture
def replay(tmp_path):
    write_split(tmp_path, "train", 4, 3)
    write_split(tmp_path, "val", 2, 3)
    module = DecodedReplay(ClipDataModule(data_cfg(tmp_path), word_tokenizer(), seed=1), passes=2, seed=1)
    module.setup("fit")
    return module


def _keys(batches):
    return [tuple(b["keys"]) for b in batches]


def test_setup_decodes_each_pass_once_with_its_own_windows(replay):
    per_pass = replay.source.batches_per_epoch()
    assert len(replay.batches) == 2 * per_pass == 12  # 12 clips / batch 2, two passes
    first, second = replay.batches[:per_pass], replay.batches[per_pass:]
    # pass p is the source's training epoch p: the same as asking the source for it, and not the other pass
    assert _keys(first) == _keys(replay.source.train_dataloader(epoch=0))
    assert _keys(first) != _keys(second)


def test_every_epoch_serves_each_decoded_batch_once_in_a_seeded_order(replay, monkeypatch):
    def epoch_keys(epoch):
        monkeypatch.setattr(replay, "_epoch", lambda: epoch)
        return _keys(replay.train_dataloader())

    decoded = sorted(_keys(replay.batches))
    assert sorted(epoch_keys(0)) == decoded == sorted(epoch_keys(1))
    assert epoch_keys(0) == epoch_keys(0)  # resumable: the order depends on (seed, epoch, rank) only
    assert epoch_keys(0) != epoch_keys(1)


def test_validation_streams_the_whole_split(replay):
    keys = sorted(k for b in replay.val_dataloader() for k in b["keys"])
    assert keys == sorted(f"val_s{s}_c{c}" for s in range(2) for c in range(3))


def test_zero_passes_is_the_streaming_default_not_a_replay(tmp_path):
    with pytest.raises(ConfigError, match="decoded_passes"):
        DecodedReplay(ClipDataModule(data_cfg(tmp_path), word_tokenizer()), passes=0, seed=0)
