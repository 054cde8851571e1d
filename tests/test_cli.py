"""The command line: the README's main job, listing commands, evaluate and reproduce; a user's
error is one line on stderr and exit status 2."""

import json
import sys

import numpy as np
import pytest

import formation_env
from formation_env.cli import main, run_episode
from formation_env.evaluation import suite_names
from formation_env.policies import policy_names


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


def test_record_and_frame_together_write_both(tmp_path, capsys):
    video, frame = tmp_path / "ep.gif", tmp_path / "last.png"
    assert main(["run", "--scenario", "paper_obstacles", "--max-cycles", "10", "--record", str(video),
                 "--frame", str(frame)]) == 0
    assert f"last frame written to {frame}" in capsys.readouterr().out
    imageio = pytest.importorskip("imageio.v2")
    last = [np.asarray(f)[..., :3] for f in imageio.get_reader(str(video))][-1]
    png = np.asarray(imageio.imread(str(frame)))[..., :3]
    assert png.shape == last.shape and (png == last).all(-1).mean() > 0.99  # the GIF's palette is near exact


BAD_TOML = "name = \n"


def _bad_input(tmp_path):
    (tmp_path / "bad.toml").write_text(BAD_TOML)
    (tmp_path / "model.zip").write_bytes(b"")
    missing = tmp_path / "nowhere" / "model.zip"
    bad, suite = str(tmp_path / "bad.toml"), str(tmp_path / "suite.toml")
    (tmp_path / "suite.toml").write_text('[[entries]]\nlabel = "x"\nscenario = "nope"\n')
    return [
        (["evaluate", "--policy", "nope"], "unknown policy 'nope'"),
        (["evaluate", "--policy", "reference", "--policy", "reference"], "'reference' is given twice"),
        (["evaluate", "--policy", f"sb3:{missing}"], "no checkpoint file"),
        (["evaluate", "--policy", "reference", "--suite", "nope"], "unknown suite 'nope'"),
        (["evaluate", "--policy", "reference", "--suite", bad], "not valid TOML"),
        (["evaluate", "--policy", "reference", "--suite", suite], "entry 'x': unknown scenario 'nope'"),
        (["evaluate", "--policy", "reference", "--episodes", "0"], "--episodes: must be >= 1, got 0"),
        (["evaluate", "--policy", "reference", "--seed", "-1"], "--seed: must be >= 0, got -1"),
        (["evaluate", "--policy", "reference", "--workers", "two"], "--workers: must be an integer >= 1, got 'two'"),
        (["run", "--scenario", "nope"], "unknown scenario 'nope'"),
        (["run", "--scenario", bad], "not valid TOML"),
        (["run", "--policy", "nope"], "unknown policy 'nope'"),
        (["run", "--seed", "-3"], "--seed: must be >= 0, got -3"),
        (["run", "--max-cycles", "0"], "--max-cycles: must be >= 1, got 0"),
        (["run", "--record", str(tmp_path / "ep.avi")], "must end in one of"),
        (["run", "--frame", str(tmp_path / "f.jpg")], "--frame must end in .png"),
        (["reproduce", "--seeds", "0"], "--seeds: must be >= 1, got 0"),
        (["reproduce", "--param", "nope=1"], "NAME a ReferenceParams field"),
        (["reproduce", "--param", "k1=-2"], "k1 must be > 0, got -2"),
        (["train", "--config", str(tmp_path / "nowhere.toml"), "--out", str(tmp_path)], "nowhere.toml"),
        (["train", "--config", bad, "--out", str(tmp_path), "--timesteps", "0"], "--timesteps: must be >= 1, got 0"),
    ]


def test_user_errors_are_one_line_and_exit_2(tmp_path, capsys):
    for argv, says in _bad_input(tmp_path):
        with pytest.raises(SystemExit) as stop:
            main(argv)
        err = capsys.readouterr().err
        assert stop.value.code == 2, argv
        assert err.startswith(f"formation-env {argv[0]}: error: ") and err.count("\n") == 1, (argv, err)
        assert says in err, (argv, err)


def test_train_config_that_is_not_toml_is_a_user_error(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    (tmp_path / "bad.toml").write_text(BAD_TOML)
    with pytest.raises(SystemExit) as stop:
        main(["train", "--config", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and "bad.toml: not valid TOML" in err


def test_checkpoint_without_stable_baselines3_names_the_extra(tmp_path, capsys, monkeypatch):
    (tmp_path / "model.zip").write_bytes(b"")
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # as if it were not installed
    with pytest.raises(SystemExit) as stop:
        main(["evaluate", "--policy", f"sb3:{tmp_path / 'model.zip'}", "--episodes", "1"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and "pip install 'formation-env[rl]'" in err


def test_help_lists_names_from_the_registries_and_defaults(capsys):
    for command, names in (("evaluate", policy_names() + suite_names()), ("run", formation_env.scenario_names())):
        with pytest.raises(SystemExit) as stop:
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert stop.value.code == 0
        assert all(name in text for name in names), (command, text)
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "seeds per scenario (>= 1) (default: 20)" in text and "(default: paper)" in text


def test_evaluate_progress_is_silent_when_stderr_is_not_a_terminal(tmp_path, capsys):
    assert main(["evaluate", "--policy", "random", "--suite", "paper", "--episodes", "1", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().err == ""


def test_recording_without_its_writer_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if it were not installed
    with pytest.raises(SystemExit) as stop:
        main(["run", "--max-cycles", "5", "--record", str(tmp_path / "ep.mp4")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and "pip install 'formation-env[video]'" in err
    assert list(tmp_path.iterdir()) == []
