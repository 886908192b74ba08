"""Fixtures for the `penumbra` command-line tests (helpers live in clitools.py)."""
from __future__ import annotations

import pytest

from clitools import Result
from harness import cli


@pytest.fixture
def penumbra(capsys):
    """Run `penumbra ARGS…` in-process via harness.cli.main; returns a Result."""

    def run(*args) -> Result:
        capsys.readouterr()  # drop anything printed before
        argv = [str(a) for a in args]
        rc = cli.main(argv)
        captured = capsys.readouterr()
        return Result(rc, captured.out, captured.err, tuple(argv))

    return run
