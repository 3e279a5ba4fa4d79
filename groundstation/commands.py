"""Command implementations behind ``gs``: load inputs, call the library, format the results.

Each function returns the process exit code; errors are raised as ``groundstation.errors``
exceptions and mapped to exit codes by ``groundstation.cli.main``.
"""

from __future__ import annotations
