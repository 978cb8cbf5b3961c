#!/usr/bin/env bash
# Installs PyTorch (CPU use; PyPI's default wheel) into bench/.venv for the PyTorch comparison of
# `lac bench learner` and for bench/torch_reference.py. Run from anywhere: bash bench/setup_torch.sh
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
python3 -m venv "$here/.venv"
"$here/.venv/bin/pip" install --quiet --upgrade pip
"$here/.venv/bin/pip" install --quiet torch numpy
"$here/.venv/bin/python" -c "import torch; print('torch', torch.__version__, 'in', '$here/.venv')"
