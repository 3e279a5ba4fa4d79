"""Helpers the tests share (pytest puts tests/ on the path: ``pythonpath`` in pyproject.toml)."""
