#!/usr/bin/env bash
# Install formation-env with its test dependencies and run the whole test suite, in two runs:
# - the main run, in the current venv: every extra but rllib, so gymnasium and PettingZoo are the
#   newest that `pip install formation-env` resolves; extra arguments go to its pytest;
# - tests/test_rllib.py in a venv of its own (.ci-rllib-venv, made on first use), since
#   ray[rllib] pins gymnasium 1.2.2.
# Each run prints the gymnasium and PettingZoo versions it tests with. FORMATION_ENV_STRICT=1
# makes a skipped test (a missing optional dependency) fail (tests/conftest.py).
# This is the README's test command; .ci/run calls it, so the two cannot drift apart.
set -euo pipefail
cd "$(dirname "$0")/.."
export SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 FORMATION_ENV_STRICT=1
python -m pip install -q --upgrade pip
python -m pip install -q -c constraints.txt -e ".[dev,rl,plots,ray]"
versions='import gymnasium, pettingzoo, sys; print(sys.argv[1], "run: gymnasium", gymnasium.__version__, "pettingzoo", pettingzoo.__version__)'
python -c "$versions" main
python -m pytest -q --ignore=tests/test_rllib.py "$@"

rllib=.ci-rllib-venv
[ -x "$rllib/bin/python" ] || python -m venv "$rllib"
"$rllib/bin/python" -m pip install -q --upgrade pip
"$rllib/bin/python" -m pip install -q -c constraints.txt -e ".[rl,rllib]" "pytest>=8"
"$rllib/bin/python" -c "$versions" RLlib
"$rllib/bin/python" -m pytest -q tests/test_rllib.py
