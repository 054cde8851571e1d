#!/usr/bin/env bash
# Install formation-env and run the main job on the built-in scenarios: the paper's controller (ours and as written)
# and the simple baselines scored on the `paper` suite (comparison table in the terminal, CSV and
# JSON under results/paper), then one episode of the default scenario paper_diamond drawn to PNG.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q -e ".[plots]"
export SDL_VIDEODRIVER=${SDL_VIDEODRIVER:-dummy} PYGAME_HIDE_SUPPORT_PROMPT=1
formation-env evaluate --policy reference --policy reference_paper --policy go_to_target --policy potential_field --policy random \
    --suite paper --episodes 5 --seed 0 --workers 2 --out results/paper
formation-env run --scenario paper_diamond --policy reference --seed 0 --frame results/paper_diamond.png
