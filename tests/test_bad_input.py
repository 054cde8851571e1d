"""Every bad input raises a clear error naming the value, and a rejected step changes nothing."""

import numpy as np
import pytest

import formation_env
from formation_env.scenarios import (
    FormationSpec,
    ObstacleSpec,
    RobotSpec,
    Scenario,
    ScenarioError,
    StructureSpec,
    scenario_from_dict,
)


@pytest.fixture
def env():
    e = formation_env.parallel_env("paper_obstacles")
    e.reset(seed=0)
    return e


def good(env):
    return {a: np.zeros(2, np.float32) for a in env.agents}


BAD = [
    (np.zeros(3), r"shape \(2,\)"),
    (np.zeros((2, 1)), r"shape \(2,\)"),
    (np.array([np.nan, 0.0]), "NaN or inf"),
    (np.array([0.0, np.inf]), "NaN or inf"),
    (np.array([np.nan, 7.0]), "NaN or inf"),
    (np.array(["a", "b"]), "dtype"),
    (None, "real number"),
]


@pytest.mark.parametrize("mode,bad,match", [(m, b, r) for m in ("clip", "error") for b, r in BAD]
                         + [("error", np.array([1.5, 0.0]), r"\[-1, 1\]")])
def test_bad_action_raises_and_changes_nothing(mode, bad, match):
    env = formation_env.parallel_env("paper_obstacles", action_bounds=mode)
    env.reset(seed=0)
    before = env.state().copy()
    actions = good(env)
    actions["robot_1"] = bad
    with pytest.raises(ValueError, match=rf"action for robot_1 .*{match}"):
        env.step(actions)
    np.testing.assert_array_equal(env.state(), before)
    env.step(good(env))  # the episode goes on


def run(actions, scenario="paper_obstacles", steps=40, **kw):
    """Observations and rewards of `steps` steps of `actions(k, agents)` from seed 0."""
    env = formation_env.parallel_env(scenario, **kw)
    env.reset(seed=0)
    out = []
    for k in range(steps):
        obs, rew, *_ = env.step(actions(k, env.agents))
        out += [obs[a].tobytes() for a in sorted(obs)] + [rew[a] for a in sorted(rew)]
    return out


def test_out_of_range_actions_saturate_by_default():
    wild = lambda k, agents: {a: np.array([3.0 * np.sin(k + i), -5.0 + k * 0.3], np.float32) for i, a in enumerate(agents)}  # noqa: E731
    clipped = lambda k, agents: {a: np.clip(v, -1, 1) for a, v in wild(k, agents).items()}  # noqa: E731
    assert run(wild) == run(clipped) == run(wild, action_bounds="clip")
    with pytest.raises(ValueError, match=r"action for robot_0 must lie in \[-1, 1\].*got array\(\[ 0\., -5\.\]"):
        run(wild, action_bounds="error")
    with pytest.raises(ValueError, match="action_bounds must be one of .*'clip', 'error'.*got 'wrap'"):
        formation_env.parallel_env("paper_obstacles", action_bounds="wrap")


@pytest.mark.parametrize("mode", ["clip", "error"])
def test_aec_view_blames_the_agent_and_recovers(mode):
    env = formation_env.env("paper_obstacles", action_bounds=mode, max_cycles=5)
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))  # robot_0
    bad = np.array([0.0, np.nan]) if mode == "clip" else np.array([0.0, 2.0])
    with pytest.raises(ValueError, match=r"action for robot_1 (contains NaN|must lie in)"):
        env.step(bad)
    assert env.agent_selection == "robot_1"  # the same agent acts again
    steps = 0
    for agent in env.agent_iter():
        _, _, term, trunc, _ = env.last()
        env.step(None if term or trunc else np.full(2, 0.5 if mode == "error" else 1.5, np.float32))
        steps += 1
    assert steps == 5 * 3 - 1 + 3  # the rest of 5 cycles of 3 robots, then their final None steps


def test_pettingzoo_clip_wrapper_over_error_mode():
    from pettingzoo.utils.env_logger import EnvLogger
    from pettingzoo.utils.wrappers import ClipOutOfBoundsWrapper

    env = ClipOutOfBoundsWrapper(formation_env.env("paper_obstacles", action_bounds="error", max_cycles=3))
    env.reset(seed=0)
    EnvLogger.flush()
    for agent in env.agent_iter():
        _, _, term, trunc, _ = env.last()
        env.step(None if term or trunc else np.array([1.5, -2.0], np.float32))
    assert sum("outside action space" in str(m) for m in EnvLogger.mqueue) == 3 * 3  # logged, then clipped
    EnvLogger.flush()


@pytest.mark.parametrize("make", [
    lambda: formation_env.parallel_env("paper_obstacles", render_mode="rgb_array"),
    lambda: formation_env.env("paper_obstacles", render_mode="rgb_array"),
    lambda: formation_env.vector_env("paper_obstacles", num_worlds=2),
])
def test_state_and_render_before_reset_raise_a_clear_error(make):
    env = make()
    calls = [env.state] + ([env.render] if hasattr(env, "render") else [])
    for call in calls:
        with pytest.raises((RuntimeError, AssertionError), match=r"reset\(\)"):
            call()
    env.reset(seed=0)
    assert all(np.size(call()) for call in calls)


def test_unknown_and_missing_agents(env):
    actions = good(env)
    actions["robot_9"] = np.zeros(2)
    with pytest.raises(ValueError, match="robot_9"):
        env.step(actions)
    actions = good(env)
    del actions["robot_0"]
    with pytest.raises(ValueError, match="robot_0"):
        env.step(actions)
    with pytest.raises(KeyError, match="robot_7"):
        env.action_space("robot_7")


def test_unknown_scenario_lists_bundled():
    with pytest.raises(ScenarioError, match="nowhere.*paper_diamond"):
        formation_env.parallel_env("nowhere")


def test_unknown_override_lists_valid_fields():
    with pytest.raises(ScenarioError, match="warp_speed.*valid.*dt"):
        formation_env.parallel_env("paper_diamond", warp_speed=3)


@pytest.mark.parametrize("field,value,match", [
    ("dt", 0.0, r"scenario.dt must be > 0 s, got 0.0"),
    ("dt", -1.0, r"scenario.dt"),
    ("v_max", -0.1, r"scenario.v_max"),
    ("assignment", "lottery", r"scenario.assignment"),
])
def test_bad_scalar_fields(field, value, match):
    with pytest.raises(ScenarioError, match=match):
        formation_env.parallel_env("paper_diamond", **{field: value})


def base(**kw):
    args = dict(robots=[RobotSpec(x=0.0, y=0.0), RobotSpec(x=-0.5, y=0.0)])
    args.update(kw)
    return Scenario(**args)


def test_robot_inside_obstacle():
    with pytest.raises(ScenarioError, match=r"robots\[0\] starts inside scenario.obstacles\[0\]"):
        base(obstacles=[ObstacleSpec(x=0.05, y=0.0, radius=0.1)])


def test_robots_overlapping():
    with pytest.raises(ScenarioError, match=r"robots\[1\] overlaps scenario.robots\[0\]"):
        base(robots=[RobotSpec(x=0.0, y=0.0), RobotSpec(x=0.1, y=0.0)])


def test_non_positive_radii():
    with pytest.raises(ScenarioError, match=r"obstacles\[0\].radius must be > 0 m, got -0.1"):
        base(obstacles=[ObstacleSpec(x=3.0, y=0.0, radius=-0.1)])
    with pytest.raises(ScenarioError, match=r"robots\[0\].radius must be > 0 m, got 0.0"):
        base(robots=[RobotSpec(x=0.0, y=0.0, radius=0.0)])


def test_formation_nodes_too_close():
    st = StructureSpec(formation=FormationSpec(nodes=((0.2, 0.0), (0.25, 0.0))))
    with pytest.raises(ScenarioError, match="closer than two robot radii"):
        base(structure=st)


def test_infeasible_turning_structure():
    from formation_env.scenarios import TrajectorySpec

    st = StructureSpec(trajectory=TrajectorySpec(kind="arc", speed=0.042, turn_rate=1.0))
    with pytest.raises(ScenarioError, match="robots could never catch it"):
        base(structure=st)


def test_unplaceable_region():
    sc = base(robots=[RobotSpec(x=(0.0, 0.01), y=(0.0, 0.01)), RobotSpec(x=(0.0, 0.01), y=(0.0, 0.01))])
    with pytest.raises(ScenarioError, match=r"robots\[1\] cannot be placed"):
        sc.sample(np.random.default_rng(0))


@pytest.mark.parametrize("data,match", [
    ({"robots": [{"x": 0.0}]}, r"scenario.robots\[0\].y is missing"),
    ({"robots": [{"x": "left", "y": 0.0}]}, r"scenario.robots\[0\].x must be"),
    ({"robots": [{"x": 0.0, "y": 0.0}], "dt": "fast"}, r"scenario.dt must be a number, got 'fast'"),
    ({"robots": [{"x": 0.0, "y": 0.0, "colour": 1}]}, r"unknown field\(s\) \['colour'\]"),
    ({}, r"scenario.robots is missing"),
])
def test_scenario_file_fields(data, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(data)


def test_random_scenario_that_can_never_be_placed_fails_on_construction():
    with pytest.raises(ScenarioError, match="cannot place 4 obstacles"):
        formation_env.parallel_env("random", trajectory="stationary", num_obstacles=4)
    formation_env.parallel_env("random", trajectory="stationary", num_obstacles=0).reset(seed=0)
