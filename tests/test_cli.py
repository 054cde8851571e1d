"""The command line: the README's main job, listing commands, evaluate and reproduce."""

import json

from formation_env.cli import main, run_episode


def test_run_prints_summary_and_writes_frame(tmp_path, capsys):
    frame = tmp_path / "frame.png"
    assert main(["run", "--scenario", "paper_diamond", "--max-cycles", "900", "--frame", str(frame)]) == 0
    out = capsys.readouterr().out
    assert "robot_3 joined at t = 40.00 s" in out and "contact events" in out
    assert frame.exists() and frame.stat().st_size > 1000


def test_run_episode_summary_numbers():
    s = run_episode("paper_obstacles", "reference", seed=0, quiet=True)
    assert s["contacts"] == {"robot": 0, "obstacle": 0, "wall": 0}
    assert max(s["final_error"].values()) < 0.01


def test_scenarios_and_suites_list(capsys):
    assert main(["scenarios"]) == 0 and "paper_obstacles" in capsys.readouterr().out
    assert main(["suites"]) == 0 and "standard" in capsys.readouterr().out


def test_evaluate_writes_tables(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["evaluate", "--policy", "reference", "--policy", "go_to_target", "--suite", "paper", "--episodes", "1",
                 "--out", str(out), "--no-progress", "--plots"]) == 0
    text = capsys.readouterr().out
    assert "reference" in text and "go_to_target" in text
    assert (out / "episodes.csv").exists() and json.loads((out / "summary.json").read_text())["reference"]
    assert (out / "plots" / "score.png").exists()


def test_record_gif(tmp_path, capsys):
    path = tmp_path / "ep.gif"
    assert main(["run", "--scenario", "paper_obstacles", "--max-cycles", "10", "--record", str(path)]) == 0
    assert path.exists()
