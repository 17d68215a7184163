"""Errors that the command line turns into one-line messages with exit status 2."""


class InputError(ValueError):
    """Bad user input. ``str(err)`` is the whole one-line message, naming the field."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}")
