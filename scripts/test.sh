#!/usr/bin/env bash
# Install formation-env with every test dependency and run the whole test suite.
# This is the README's test command; .ci/run calls it, so the two cannot drift apart.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q --upgrade pip
python -m pip install -q -c constraints.txt -e ".[dev,rl,plots,rllib]"
export SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
python -m pytest -q "$@"
