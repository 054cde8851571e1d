"""scripts/test.sh's strict run: with FORMATION_ENV_STRICT=1 a test that skips (a missing optional
dependency) fails, so CI cannot pass with part of the suite silently left out."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def run_pytest(folder, strict):
    env = {k: v for k, v in os.environ.items() if k != "FORMATION_ENV_STRICT"}
    env.update({"FORMATION_ENV_STRICT": "1"} if strict else {})
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(folder)], env=env,
                          cwd=folder, capture_output=True, text=True, timeout=120)


def test_a_skip_fails_a_strict_run(tmp_path):
    shutil.copy(TESTS / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_missing.py").write_text(
        'import pytest\n\nmissing = pytest.importorskip("no_such_module_xyz")\n\n\ndef test_uses_it():\n    pass\n')
    (tmp_path / "test_present.py").write_text("def test_fine():\n    pass\n")
    relaxed, strict = run_pytest(tmp_path, False), run_pytest(tmp_path, True)
    assert relaxed.returncode == 0 and "1 passed, 1 skipped" in relaxed.stdout
    assert strict.returncode != 0 and "skipped in a strict run" in strict.stdout and "no_such_module_xyz" in strict.stdout

