"""The docs cannot drift from the code: generated tables are current, examples run, files load."""

import difflib
import re
from pathlib import Path

import numpy as np
import pytest

import formation_env
from tools import docs_tables
from formation_env.sim.observations import state_size
from formation_env.scenarios import _REGISTRY, load_scenario

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
_BLOCK = re.compile(r"```(python|toml)\n(.*?)```", re.S)
_GENERATED = re.compile(r"<!-- BEGIN GENERATED: (\w+) -->.*?<!-- END GENERATED: \1 -->", re.S)


def blocks(name, lang):
    """Code blocks of language `lang` in docs/`name`, outside generated sections."""
    text = _GENERATED.sub("", (DOCS / name).read_text())
    return [body for kind, body in _BLOCK.findall(text) if kind == lang]


# --- generated sections -------------------------------------------------------------------

EXPECTED_SECTIONS = {
    "observations.md": ["observations", "features", "state"],
    "units.md": ["units"],
    "scenarios.md": ["bundled", "scenario_fields", "random", "errors"],
    "sensing.md": ["sensing"],
}


@pytest.mark.parametrize("name", sorted(p.name for p in DOCS.glob("*.md")))
def test_generated_sections_match_the_code(name):
    text = (DOCS / name).read_text()
    fresh = docs_tables.render_file(text)
    if fresh != text:
        diff = "".join(difflib.unified_diff(text.splitlines(True), fresh.splitlines(True), f"docs/{name}", "generated", n=1))
        pytest.fail(f"docs/{name} is stale; run `python -m tools.docs_tables`:\n{diff[:4000]}")


@pytest.mark.parametrize("name", sorted(EXPECTED_SECTIONS))
def test_expected_sections_are_present(name):
    assert docs_tables.sections_in((DOCS / name).read_text()) == EXPECTED_SECTIONS[name]


def test_every_scenario_field_is_documented():
    assert docs_tables.undocumented_fields() == [], "add unit and meaning to docs_tables.FIELD_DOCS"


def test_observation_table_has_one_row_per_entry():
    layout = formation_env.parallel_env().observation_layout
    rows = [line for line in docs_tables.observation_table(layout.obstacles, layout.robots).splitlines()[2:] if line]
    assert len(rows) == layout.size


@pytest.mark.parametrize("scenario", formation_env.scenario_names())
def test_state_layout_matches_state_vector(scenario):
    env = formation_env.parallel_env(scenario, max_cycles=3)
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    dims = env.scenario.dims()
    offsets = docs_tables.state_offsets(dims)
    start, rep, width = offsets["progress"]
    assert start + rep * width == state_size(dims) == env.state().shape[0]
    state, sim = env.state(), env.sim
    s0, n, w = offsets["robot slot"]
    robots = state[s0:s0 + n * w].reshape(n, w)
    present = sim.present[0]
    np.testing.assert_allclose(robots[present, 1:3], sim.world.pose[0, present, :2], atol=1e-5)
    np.testing.assert_allclose(robots[present, 3], np.cos(sim.world.pose[0, present, 2]), atol=1e-5)
    t0 = offsets["main target"][0]
    np.testing.assert_allclose(state[t0:t0 + 2], sim.target[0, :2], atol=1e-5)
    s0, k, w = offsets["node"]
    nodes = state[s0:s0 + k * w].reshape(k, w)
    np.testing.assert_allclose(nodes[:, 0], sim.node_mask[0])
    np.testing.assert_allclose(nodes[sim.node_mask[0], 1:3], sim.node_pos[0, sim.node_mask[0]], atol=1e-5)
    assert state[-1] == pytest.approx(1 / 3)


def test_docs_tables_check_mode_reports_up_to_date(capsys):
    assert docs_tables.main(["--check"]) == 0
    assert "up to date" in capsys.readouterr().out


# --- examples -----------------------------------------------------------------------------

PYTHON_BLOCKS = [(name, i, body) for name in ("getting_started.md", "observations.md", "rewards.md",
                                              "scenarios.md", "architecture.md", "sensing.md")
                 for i, body in enumerate(blocks(name, "python"))]


@pytest.fixture
def docs_sandbox(monkeypatch):
    """Headless pygame, cwd at the repository root, scenario registry restored afterwards."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    monkeypatch.chdir(ROOT)
    saved = dict(_REGISTRY)
    yield
    _REGISTRY.clear()
    _REGISTRY.update(saved)


def test_getting_started_has_examples():
    assert len(blocks("getting_started.md", "python")) >= 5


@pytest.mark.parametrize("name,index,body", PYTHON_BLOCKS, ids=[f"{n}-{i}" for n, i, _ in PYTHON_BLOCKS])
def test_python_block_runs(name, index, body, docs_sandbox):
    exec(compile(body, f"docs/{name} block {index}", "exec"), {"__name__": "__main__"})


TOML_BLOCKS = [(name, i, body) for name in ("scenarios.md", "rewards.md", "sensing.md") for i, body in enumerate(blocks(name, "toml"))]


@pytest.mark.parametrize("name,index,body", TOML_BLOCKS, ids=[f"{n}-{i}" for n, i, _ in TOML_BLOCKS])
def test_toml_block_loads(name, index, body, tmp_path):
    if "[[robots]]" not in body and "kind" not in body:  # a fragment: give it the one required table
        body = "[[robots]]\nx = 0.0\ny = 0.0\n\n" + body
    path = tmp_path / f"example_{index}.toml"
    path.write_text(body)
    env = formation_env.parallel_env(str(path), max_cycles=5)
    env.reset(seed=0)
    while env.agents:
        env.step({a: env.action_space(a).sample() for a in env.agents})


def test_worked_example_file_is_the_documented_one():
    text = (DOCS / "scenarios.md").read_text()
    documented = re.search(r"`wedge_turn\.toml`:\n\n```toml\n(.*?)```", text, re.S).group(1)
    path = DOCS / "examples" / "wedge_turn.toml"
    assert path.read_text() == documented
    scenario = load_scenario(path)
    assert scenario.dims() == (4, 1, 4, 2, 1) and scenario.cycles == 1200
    env = formation_env.parallel_env(str(path))
    env.reset(seed=0)
    assert env.agents == ["robot_0", "robot_1", "robot_2"]
    env.max_cycles = 401
    while env.agents:
        _, _, _, _, infos = env.step({a: np.array([-1.0, 0.0]) for a in env.agents})
    assert "robot_3" in infos and infos["robot_3"]["t"] == pytest.approx(20.05)
