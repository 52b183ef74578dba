"""The one exception type for bad user input.

Readers raise :class:`InputError` with the offending file and what is wrong, before any work
starts; the CLI prints it as one line (``error: <file>: <problem>``) and exits with status 2.
"""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad input: names the file (or folder) and the problem."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path is not None else problem)
