"""The base of every error a user can cause (bad file, bad argument): one line, exit code 2."""


class UserError(Exception):
    """An error the user caused; its text is one line, shown as is, and the CLI exits 2."""
