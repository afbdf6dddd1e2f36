"""UsageError: bad input from the user, reported as one line with exit status 2 (no traceback)."""


class UsageError(Exception):
    """Bad input from the user: reported as one line, exit status 2."""
