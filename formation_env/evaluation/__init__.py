"""Scoring: per-episode metrics, the evaluation harness over suites, the paper's reproduction."""

from .harness import engine_fingerprint, evaluate, format_table, load_suite, suite_names

__all__ = ["engine_fingerprint", "evaluate", "format_table", "load_suite", "suite_names"]
