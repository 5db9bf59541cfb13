"""Data: the clip-shard reader, feature/target builders shared by training and the agent, the data module."""

from lad_drive.data.reader import decode_clip, read_clips

__all__ = ["decode_clip", "read_clips"]
