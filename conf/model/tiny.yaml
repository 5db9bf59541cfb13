# CPU-sized LAD-Drive: same architecture as the paper config, small widths, random-initialised LLM.
name: lad_drive_tiny
