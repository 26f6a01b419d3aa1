"""The error every command turns into one line (``boss: error: ...``) and exit status 1."""


class UserError(Exception):
    """A problem with what the user asked for; printed as one line, exit status 1."""
