"""User-facing errors: the CLI prints them as one line and exits with code 2."""


class MMFPError(Exception):
    """A problem with the user's input (bad task, bad file, bad text...).

    The message must say what is wrong and how to fix it, in one line.
    """


class DataValidationError(MMFPError):
    """A data set failed validation on load (shape, finite values, rotations...)."""
