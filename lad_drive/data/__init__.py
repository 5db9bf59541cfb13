"""Data: the clip-shard reader, feature/target builders shared by training and the agent, the data module."""
