import os

import pytest

# Tests never open a window or need a sound card.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

# scripts/test.sh (and so CI) sets FORMATION_ENV_STRICT=1: there every optional dependency is
# installed, so a test that skips (pytest.importorskip, skipif) means a broken install and fails.
STRICT = os.environ.get("FORMATION_ENV_STRICT") == "1"


def _fail_if_skipped(report):
    if STRICT and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"skipped in a strict run (FORMATION_ENV_STRICT=1, set by scripts/test.sh): {reason}"
    return report


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    return _fail_if_skipped((yield))


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector):
    return _fail_if_skipped((yield))
