"""Errors reported to the user as one line and an exit status (never a traceback).

They live in bus/ so that every part (the components' own `aquabev sim ...` subcommands, the profile
loader) raises them without importing the shell (`aquabev/`); the CLI maps them to the exit status.
"""


class CliError(Exception):
    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code


class UsageError(CliError):
    """Bad input from the user: a wrong path, a malformed file, a bad option value. Exit status 2."""

    def __init__(self, message: str):
        super().__init__(message, 2)


class ProfileError(Exception):
    """A profile that cannot be used. str() is the one-line message for the user."""
