"""The package's shape (issue 20): small functions, few parameters, imports flowing one way."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "formation_env"
FILES = sorted(PACKAGE.rglob("*.py"))


def functions():
    for path in FILES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path.relative_to(PACKAGE.parent), node


def parameters(f):
    a = f.args
    return len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)


def test_no_function_is_longer_than_80_lines():
    assert not [f"{p}:{f.lineno} {f.name}" for p, f in functions() if f.end_lineno - f.lineno + 1 > 80]


def test_no_function_has_more_than_12_parameters():
    assert not [f"{p}:{f.lineno} {f.name} ({parameters(f)})" for p, f in functions() if parameters(f) > 12]


def test_the_package_stays_within_its_line_budget():
    assert sum(len(p.read_text().splitlines()) for p in FILES) <= 9979  # 0.2.0 left it at 6,973 (#20); #21 and #25 brought it to 7,628, #22 (features, mixtures, imitation, central critic, curves) to 8,423; #24 items 1-3 (sensing range, lidar, walls) added 192 to 8,634 and raised the budget by as much; #24 items 4-5 (noise, delay, communication range) added 373 to 9,007, #24 item 7 (suite conditions, robustness table and figure) 112 and #23 items 2-4 (growing random start box, grid shape, node-grid assignment, swarm rendering) 194, to 9,314, and raised it by as much; #22's learning-rate schedule 18, to 9,332; #23 item 1 (neighbour grid, shaped so that small worlds do not pay for it) 507, to 9,839, and the assignment's free-node scan 18, to 9,857, and raised it by as much; #22's [init] warm start from a checkpoint 45, to 9,902, and feature set 2 (the signed node offset) 22, to 9,924, and [init] from set 1 to set 2 7, to 9,931, and the "deploy" decision period 2, to 9,933, and one critic_warmup check for both warm starts and [env] features checked once in load_config 6, to 9,939; #23's k-d tree assignment -3 and overlap resolution looking only from the robots that moved 43, to 9,979; new capabilities pay for their lines here


def _imports():
    """{module: the formation_env modules it imports, anywhere in the file}."""
    graph = {}
    for path in FILES:
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        face = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if face else parts)
        here = name.split(".") if face else name.split(".")[:-1]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = here[:len(here) - node.level + 1] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                deps |= {mod} | {f"{mod}.{a.name}" for a in node.names}
        graph[name] = deps
    return {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}


def test_no_import_cycle():
    """No module imports, through others, a module that imports it back (packages' faces,
    which only hand names on, are stepped over)."""
    graph = _imports()
    faces = {m for m in graph if (PACKAGE.parent / m.replace(".", "/") / "__init__.py").exists()}

    def reach(start):
        seen, todo = set(), [start]
        while todo:
            for d in graph[todo.pop()] - faces - seen:
                seen.add(d)
                todo.append(d)
        return seen

    reached = {m: reach(m) for m in graph if m not in faces}
    assert not sorted((m, d) for m in reached for d in reached[m] if d in reached and m in reached[d])
