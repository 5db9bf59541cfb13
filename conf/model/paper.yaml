# Paper-sized LAD-Drive: LMDrive vision encoder, BERT-base Q-Former, LLaVA-v1.5-7B, d = 512.
name: lad_drive_paper
