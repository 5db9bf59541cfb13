"""Closed-loop agent shared by the embedded world and CARLA: frame buffer, PID controllers, adapters."""
