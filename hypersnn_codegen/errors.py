"""The one exception type a user sees: the CLI prints its message as one line and exits 2."""


class HypersnnError(Exception):
    """A problem with the user's input (a file, an argument, a model) that we can name."""
