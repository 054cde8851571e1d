#!/usr/bin/env bash
# Install formation-env and run the main job on the built-in default scenario (paper_diamond):
# the paper's controller for one episode, a summary in the terminal and the last frame as PNG.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q -e .
export SDL_VIDEODRIVER=${SDL_VIDEODRIVER:-dummy} PYGAME_HIDE_SUPPORT_PROMPT=1
formation-env run --scenario paper_diamond --policy reference --seed 0 --frame out/paper_diamond.png
