"""Errors a command reports to the user as one line and an exit status (never a traceback)."""


class CliError(Exception):
    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code


class UsageError(CliError):
    """Bad input from the user: a wrong path, a malformed file, a bad option value. Exit status 2."""

    def __init__(self, message: str):
        super().__init__(message, 2)
