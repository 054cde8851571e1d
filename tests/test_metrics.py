"""Metrics on hand-built trajectories with known answers, and on a recorded episode."""

import numpy as np
import pytest

import formation_env
from formation_env.evaluation.metrics import EpisodeRecorder, EpisodeTrace, converge_time, episode_metrics, formation_error


def trace_of(errors, dt=0.1, contacts=None, n_nodes=None):
    errors = np.asarray(errors, float)
    t_len, n = errors.shape
    k = n_nodes or n
    node_pos = np.zeros((t_len, k, 2))
    node_pos[:, :, 1] = np.arange(k)
    pose = np.zeros((t_len, n, 3))
    pose[:, :, 0] = errors  # robot i sits errors[:, i] m to the right of node i
    pose[:, :, 1] = np.arange(n)
    return EpisodeTrace(
        t=np.arange(t_len) * dt, present=np.ones((t_len, n), bool), error=errors, pose=pose,
        omega=np.zeros((t_len, n)), node_pos=node_pos, node_mask=np.ones((t_len, k), bool),
        contacts=np.zeros((t_len, n, 3), np.int64) if contacts is None else contacts,
        gap_robot=np.full((t_len, n), 0.5), gap_obstacle=np.full((t_len, n), np.inf), avoiding=None, events=[],
    )


def test_robot_sitting_on_its_node_has_zero_error():
    row = episode_metrics(trace_of(np.zeros((200, 3))))
    assert row["formation_error_mean"] == 0 and row["formation_error_final"] == 0 and row["shape_error_mean"] == 0
    assert row["converge_time"] == 0.0 and row["success"] and row["score"] == pytest.approx(100.0)
    assert row["path_length"] == 0.0


def test_convergence_time_of_a_constructed_error_is_exact():
    t = np.arange(0, 30, 0.1)
    e = np.where(t < 7.0, 0.5, 0.001)
    e[(t > 9.0) & (t < 9.35)] = 0.3  # a relapse at 9 s: convergence only counts from 9.4 s
    assert converge_time(t, e, 0.02, 5.0) == pytest.approx(9.4)
    assert converge_time(t, np.full_like(t, 0.5), 0.02, 5.0) is None
    # reached too late to hold 5 s inside the episode
    assert converge_time(t, np.where(t < 27, 0.5, 0.0), 0.02, 5.0) is None


def test_scripted_collision_is_counted_once():
    contacts = np.zeros((100, 2, 3), np.int64)
    contacts[40, :, 0] = 1  # one robot-robot contact seen by both robots
    contacts[60, 1, 1] = 1  # one robot-obstacle contact
    row = episode_metrics(trace_of(np.zeros((100, 2)), contacts=contacts))
    assert row["collisions_robot"] == 1 and row["collisions_obstacle"] == 1 and not row["collision_free"]
    assert not row["success"] and row["score"] == pytest.approx(100 / 3)


def test_shape_error_ignores_assignment():
    tr = trace_of(np.zeros((10, 2)))
    tr.pose[:, 0, 1], tr.pose[:, 1, 1] = 1.0, 0.0  # robots swapped: assigned error 1 m, shape error 0
    tr.error[:] = 1.0
    row = episode_metrics(tr)
    assert row["formation_error_mean"] == pytest.approx(1.0) and row["shape_error_mean"] == pytest.approx(0.0)


def test_recorder_on_a_real_episode_sees_the_join():
    env = formation_env.parallel_env("paper_diamond", max_cycles=1000)
    env.reset(seed=0)
    rec = EpisodeRecorder(env)
    rec.record()
    while env.agents:
        env.step({a: np.zeros(2) for a in env.agents})
        rec.record()
    tr = rec.trace()
    assert tr.t.shape == (1001,) and tr.events == [pytest.approx(40.0)]
    e = formation_error(tr)
    assert np.all(np.isfinite(e))
    row = episode_metrics(tr)
    assert row["reconfigurations"] == 1 and row["converge_time"] is None and row["score"] < 10
