"""Network features (policies/features.py) and the SB3 adapter's mixtures and staggered resets."""

import numpy as np
import pytest

from formation_env.envs.vector import FormationVectorEnv
from formation_env.policies import make_policy
from formation_env.policies.features import GAP_SCALES, NODE_SCALES, feature_names, feature_size, features
from formation_env.scenarios import scenario_names
from formation_env.sim.observations import ObservationLayout

LAYOUT = ObservationLayout(obstacles=2, robots=1)
V_MAX, OMEGA_MAX = 0.15, 4.0


def _obs(**fields):
    """One raw observation of LAYOUT with the named head fields and neighbour blocks set."""
    names = [name for _, name, _, _ in LAYOUT.fields()]
    row = np.zeros(LAYOUT.size)
    for name, value in fields.items():
        row[names.index(name)] = value
    return row


def _feature(row, name):
    return row[[n for n, _ in feature_names(LAYOUT)].index(name)]


@pytest.mark.parametrize("name", scenario_names())
def test_features_stay_in_unit_range_on_every_bundled_scenario(name):
    """No feature reaches past [-1, 1] (the clip a normalizer would apply) on any bundled
    scenario, under the reference controller, joins, leaves and reshapes included."""
    env = FormationVectorEnv(name, num_worlds=2, seed=0)
    policy = make_policy("reference", env)
    obs, _ = env.reset()
    sc, top = env.scenario, 0.0
    for _ in range(min(env.sim.max_cycles, 300)):
        x = features(obs, env.observation_layout, sc.v_max, sc.omega_max, 2)  # set 2 holds set 1
        assert x.shape == (*obs.shape[:2], feature_size(env.observation_layout, 2)) and np.isfinite(x).all()
        top = max(top, float(np.abs(x).max()))
        obs, *_ = env.step(policy.act_batch(obs))
    assert top <= 1.0


def test_absent_slot_and_empty_neighbour_slots_read_far_not_beside_you():
    absent = features(np.zeros(LAYOUT.size), LAYOUT, V_MAX, OMEGA_MAX)
    assert not absent.any()
    lone = features(_obs(radius=0.065, has_node=1.0, node_x=0.3), LAYOUT, V_MAX, OMEGA_MAX)
    touching = features(_obs(radius=0.065, robot0_mask=1.0, robot0_x=0.13, robot0_radius=0.065), LAYOUT, V_MAX, OMEGA_MAX)
    for s in GAP_SCALES:
        assert _feature(lone, f"robot0_near_{round(s * 100)}cm") == 0.0  # empty: infinitely far
        assert _feature(touching, f"robot0_near_{round(s * 100)}cm") == pytest.approx(1.0)  # surfaces touch
    assert _feature(touching, "robot0_bearing_cos") == pytest.approx(1.0)


@pytest.mark.parametrize("x, y", [(0.3, 0.0), (-0.01, 0.02), (2.0, -1.5)])
def test_node_features_resolve_distance_at_every_scale(x, y):
    row = features(_obs(radius=0.065, has_node=1.0, node_x=x, node_y=y, speed=0.075, turn_rate=-2.0),
                   LAYOUT, V_MAX, OMEGA_MAX)
    d = np.hypot(x, y)
    for s in NODE_SCALES:
        assert _feature(row, f"node_near_{round(s * 100)}cm") == pytest.approx(np.exp(-d / s), rel=1e-6, abs=1e-7)
    assert (_feature(row, "node_bearing_cos"), _feature(row, "node_bearing_sin")) == pytest.approx((x / d, y / d))
    assert (_feature(row, "speed"), _feature(row, "turn_rate")) == pytest.approx((0.5, -0.5))
    # no node: every node feature reads 0 ("far"), whatever the raw fields held
    assert not any(_feature(features(_obs(radius=0.065), LAYOUT, V_MAX, OMEGA_MAX), f"node_near_{round(s * 100)}cm")
                   for s in NODE_SCALES)


def test_features_name_a_short_observation():
    with pytest.raises(ValueError, match="layout's 30 entries"):
        features(np.zeros((3, 10)), LAYOUT, V_MAX, OMEGA_MAX)


def test_feature_set_2_gives_the_node_offset_signed_and_continuous_through_the_node():
    """Set 2 is set 1 plus tanh(x / s), tanh(y / s) of the node offset: passing the node moves
    them smoothly through 0, where set 1's bearing jumps from +1 to -1."""
    names = [n for n, _ in feature_names(LAYOUT, 2)]
    assert names[:feature_size(LAYOUT)] == [n for n, _ in feature_names(LAYOUT)]
    assert names[feature_size(LAYOUT):] == ["node_x_2cm", "node_y_2cm", "node_x_10cm", "node_y_10cm"]
    rows = {x: features(_obs(radius=0.065, has_node=1.0, node_x=x, node_y=0.001), LAYOUT, V_MAX, OMEGA_MAX, 2)
            for x in (-1e-4, 1e-4, 0.01)}
    ahead, behind = rows[1e-4], rows[-1e-4]
    assert np.array_equal(ahead[:feature_size(LAYOUT)], features(_obs(radius=0.065, has_node=1.0, node_x=1e-4, node_y=0.001),
                                                                 LAYOUT, V_MAX, OMEGA_MAX))
    assert abs(_feature(ahead, "node_bearing_cos") - _feature(behind, "node_bearing_cos")) > 0.19  # set 1 jumps
    assert abs(ahead[names.index("node_x_2cm")] - behind[names.index("node_x_2cm")]) < 0.011
    assert rows[0.01][names.index("node_x_2cm")] == pytest.approx(np.tanh(0.5), rel=1e-6)
    assert rows[0.01][names.index("node_y_10cm")] == pytest.approx(np.tanh(0.01), rel=1e-5)
    assert not features(np.zeros(LAYOUT.size), LAYOUT, V_MAX, OMEGA_MAX, 2).any()  # an absent slot stays all zero


@pytest.mark.parametrize("value", [3, "2", 1.5, None])
def test_an_unknown_feature_set_is_named(value):
    from formation_env.envs.sb3_vec import FormationSB3VecEnv

    with pytest.raises(ValueError, match=rf"features must be true, false, 1 or 2 \(the feature set\), got {value!r}"):
        FormationSB3VecEnv(FormationVectorEnv(num_worlds=1, num_robots=3), features=value)
