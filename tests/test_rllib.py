"""The RLlib example trains one iteration on our parallel_env (local Ray). scripts/test.sh runs
this file in a venv of its own (.ci-rllib-venv): ray[rllib] pins gymnasium 1.2.2, the main run
uses the newest."""

import sys
from pathlib import Path

import pytest

pytest.importorskip("ray.rllib", reason="ray[rllib] not installed (scripts/test.sh installs it in .ci-rllib-venv)")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "baselines"))

import rllib_ppo  # noqa: E402


def test_rllib_example_runs_one_iteration(tmp_path):
    history = rllib_ppo.main(["--iterations", "1", "--max-cycles", "100", "--out", str(tmp_path)])
    assert len(history) == 1 and history[0]["env_steps"] and history[0]["env_steps"] >= 800
    assert (tmp_path / "history.json").exists() and (tmp_path / "checkpoint").exists()
