# Every root comes from an environment variable with a relative default: no absolute paths in configs.
root_dir: ${oc.env:LAD_ROOT,.}
data_dir: ${oc.env:LAD_DATA_DIR,${paths.root_dir}/data}
output_dir: ${oc.env:LAD_OUTPUT_DIR,${paths.root_dir}/outputs}
run_dir: ${paths.output_dir}/${run_name}

# Paper-scale inputs supplied by the user (null = not available; code that needs one says which key to set).
dataset_root: ${oc.env:LAD_DATASET_ROOT,null}        # LMDrive / GraphPilot root with route folders or .tar.zst archives
llm_path: ${oc.env:LAD_LLM_PATH,null}                # local LLaVA-v1.5-7B / Vicuna / LLaMA folder
vision_encoder_ckpt: ${oc.env:LAD_VISION_ENCODER_CKPT,null}  # LMDrive vision-encoder-r50.pth.tar
lad_drive_ckpt: ${oc.env:LAD_UPSTREAM_CKPT,null}     # upstream LAD-Drive checkpoint_<epoch>.pth (parity evaluation)
lmdrive_ckpt: ${oc.env:LAD_LMDRIVE_CKPT,null}        # LMDrive instruction-finetuned checkpoint (model=paper's init_from)
