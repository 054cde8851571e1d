"""Evaluation harness: same seed same table, workers and resume do not change results."""

import io
import json
import shutil
import sys
from pathlib import Path

import pytest

import formation_env
from formation_env.evaluation import engine_fingerprint, evaluate, format_table, load_suite, suite_names

SUITE_TOML = """
name = "tiny"
description = "two short episodes for tests"
[[entries]]
label = "obstacles_short"
scenario = "paper_obstacles"
overrides = { max_cycles = 150 }
[[entries]]
label = "random_short"
scenario = "random"
overrides = { max_cycles = 120, num_robots = 3, num_obstacles = 3 }
"""


@pytest.fixture
def suite(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SUITE_TOML)
    return str(path)


def test_bundled_suites_load():
    assert {"paper", "standard", "stress"} <= set(suite_names())
    _, entries = load_suite("standard")
    assert len(entries) >= 8


def test_same_seed_same_csv_and_workers_do_not_matter(suite, tmp_path):
    evaluate(["reference", "random"], suite, episodes=2, seed=3, out=tmp_path / "a", workers=1, progress=False)
    evaluate(["reference", "random"], suite, episodes=2, seed=3, out=tmp_path / "b", workers=2, progress=False)
    a = (tmp_path / "a" / "episodes.csv").read_text()
    assert a == (tmp_path / "b" / "episodes.csv").read_text()
    header = a.splitlines()[0].split(",")
    for col in ["policy", "scenario", "seed", "formation_error_mean", "formation_error_final", "converge_time",
                "collisions_robot", "collisions_obstacle", "collisions_wall", "min_clearance", "success", "score"]:
        assert col in header
    assert len(a.splitlines()) == 1 + 2 * 2 * 2
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["reference"]["obstacles_short"]["score"]["n"] == 2
    assert "reference" in format_table(summary)


def test_resume_skips_finished_episodes(suite, tmp_path):
    out = tmp_path / "r"
    evaluate(["random"], suite, episodes=2, seed=0, out=out, progress=False)
    full = (out / "episodes.csv").read_text()
    lines = (out / "episodes.jsonl").read_text().splitlines()
    (out / "episodes.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:10])  # cut mid-line
    (out / "episodes.csv").unlink()
    evaluate(["random"], suite, episodes=2, seed=0, out=out, progress=False)
    assert (out / "episodes.csv").read_text() == full
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 2 + 1 + 2  # 2 kept, 1 broken, 2 redone


def test_resume_reruns_episodes_of_other_engine_code(suite, tmp_path, capsys):
    out = tmp_path / "r"
    evaluate(["random"], suite, episodes=1, seed=0, out=out, progress=False)
    full = (out / "episodes.csv").read_text()
    path = out / "episodes.jsonl"
    records = [json.loads(line) for line in path.read_text().splitlines()]
    assert {r["engine"] for r in records} == {engine_fingerprint()}
    records[0]["engine"] = "0" * 12  # as if recorded before an engine change
    records[0]["score"] = -1.0
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    evaluate(["random"], suite, episodes=1, seed=0, out=out, progress=True)
    assert "1 episodes recorded by other formation_env code" in capsys.readouterr().err
    assert (out / "episodes.csv").read_text() == full  # the stale record was run again, not reused


def test_ray_backend_matches_local(suite, tmp_path):
    pytest.importorskip("ray")
    local, _ = evaluate(["random"], suite, episodes=1, seed=0, progress=False)
    remote, _ = evaluate(["random"], suite, episodes=1, seed=0, backend="ray", workers=1, progress=False)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "error_curve"} for r in rows]  # noqa: E731
    assert json.dumps(strip(local), default=str) == json.dumps(strip(remote), default=str)


def _suite_of(tmp_path, scenario, name="one.toml"):
    path = tmp_path / name
    path.write_text(f'[[entries]]\nlabel = "short"\nscenario = "{scenario}"\noverrides = {{ max_cycles = 100 }}\n')
    return str(path)


def test_a_changed_scenario_file_reruns_its_episodes(tmp_path):
    """The resume key holds the scenario file's content: an edited TOML at the same path is run again."""
    scenario = tmp_path / "mine.toml"
    original = (Path(formation_env.__file__).parent / "scenarios" / "data" / "paper_obstacles.toml").read_text()
    scenario.write_text(original)
    suite = _suite_of(tmp_path, scenario.as_posix())
    evaluate(["reference"], suite, episodes=1, out=tmp_path / "r", progress=False)
    before = (tmp_path / "r" / "episodes.csv").read_text()
    scenario.write_text(original.replace("speed = 0.042", "speed = 0.08"))
    evaluate(["reference"], suite, episodes=1, out=tmp_path / "r", progress=False)
    evaluate(["reference"], suite, episodes=1, out=tmp_path / "fresh", progress=False)
    after = (tmp_path / "r" / "episodes.csv").read_text()
    assert after != before and after == (tmp_path / "fresh" / "episodes.csv").read_text()


def test_fresh_ignores_and_overwrites_recorded_episodes(suite, tmp_path):
    out = tmp_path / "r"
    evaluate(["random"], suite, episodes=1, seed=0, out=out, progress=False)
    full = (out / "episodes.csv").read_text()
    path = out / "episodes.jsonl"
    records = [{**json.loads(line), "score": -1.0} for line in path.read_text().splitlines()]
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    rows, _ = evaluate(["random"], suite, episodes=1, seed=0, out=out, progress=False)
    assert [r["score"] for r in rows] == [-1.0, -1.0]  # a resumed run reuses what it recorded
    evaluate(["random"], suite, episodes=1, seed=0, out=out, progress=False, fresh=True)
    assert (out / "episodes.csv").read_text() == full
    assert len(path.read_text().splitlines()) == 2  # overwritten, not appended to


def test_a_policy_given_twice_is_an_error(suite):
    with pytest.raises(ValueError, match="'random' is given twice"):
        evaluate(["random", "reference", "random"], suite, episodes=1, progress=False)


@pytest.fixture(scope="module")
def two_checkpoints(tmp_path_factory):
    """Two real PPO checkpoints (a few hundred robot transitions each, different seeds)."""
    pytest.importorskip("stable_baselines3")
    from formation_env.training.train import load_config, train

    cfg = load_config("baselines/configs/ppo_residual_apf4.toml")
    cfg["env"].update(num_worlds=2, num_robots=3, num_obstacles=1, max_cycles=40)
    cfg["algo"].update(n_steps=32, batch_size=64, n_epochs=1)
    cfg["train"].update(timesteps=192, torch_threads=1, curriculum_obstacles=[1])
    cfg.pop("eval")
    dirs = [tmp_path_factory.mktemp(f"ckpt{seed}") for seed in (0, 1)]
    for seed, out in zip((0, 1), dirs):
        train(cfg, out, seed=seed, progress=False)
    return dirs


def test_a_replaced_checkpoint_reruns_its_episodes(two_checkpoints, suite, tmp_path):
    """Replacing model.zip (and its vecnormalize.pkl, config.json) at the same path gives the new
    model's scores, not the rows recorded for the old one."""
    a, b = two_checkpoints
    live = tmp_path / "live"
    live.mkdir()
    policy = f"sb3:{live / 'model.zip'}"

    def install(src):
        for name in ("model.zip", "vecnormalize.pkl", "config.json"):
            shutil.copy(src / name, live / name)

    install(a)
    evaluate([policy], suite, episodes=1, out=tmp_path / "r", progress=False)
    old = (tmp_path / "r" / "episodes.csv").read_text()
    install(b)
    evaluate([policy], suite, episodes=1, out=tmp_path / "fresh", progress=False)
    new = (tmp_path / "fresh" / "episodes.csv").read_text()
    assert new != old  # the two models score differently, so the check below can tell them apart
    evaluate([policy], suite, episodes=1, out=tmp_path / "r", progress=False)
    assert (tmp_path / "r" / "episodes.csv").read_text() == new


def test_progress_bar_is_tqdm_on_a_terminal(suite, monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    screen = Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    evaluate(["random"], suite, episodes=1, progress=True)
    text = screen.getvalue()
    assert "2/2" in text and ("episode/s" in text or "s/episode" in text)
