"""What the tests of the command line's error handling share."""

from __future__ import annotations


def one_line_error(err: str, command: str) -> str:
    """The last line of stderr, checked to be the CLI's one-line error (no traceback)."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert lines, "no error message"
    assert lines[-1].startswith(f"slipmpc {command}: error: "), err
    return lines[-1]
