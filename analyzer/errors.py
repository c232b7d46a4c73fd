"""The one error type the CLI turns into `servoshark: error: ...` and exit 2."""


class UsageError(Exception):
    """Bad input or usage; str() is one line for the user."""
