#!/usr/bin/env bash
# Wheels that the GPU machine lent by the `device` tool lacks for the latency benchmarks (its image has torch,
# transformers, timm, numpy, rich, ... but not Hydra/OmegaConf/diffusers), for its Python 3.12. Run here, from the
# repository root (the versions the project's tests run with here); the folder is ignored by git and travels with
# `carry: [".whl"]` (see gpu_latency.sh).
set -euo pipefail
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo '/.whl/' >> .git/info/exclude
PLATFORMS=(--platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64)
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${PLATFORMS[@]}" \
    -d .whl hydra-core==1.3.8 omegaconf==2.3.1 diffusers==0.43.0 importlib-metadata==8.7.0
# (importlib-metadata 8.7: later ones need lazy-importer, which the image lacks.)
# antlr4 (OmegaConf's parser) is published as a source archive only: build its pure-Python wheel here.
python3 -m pip wheel -q --no-deps -w .whl antlr4-python3-runtime==4.9.3
ls -1 .whl
