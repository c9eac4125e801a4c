"""The ``reach-nnmpc`` sub-commands, one module each (``register(subparsers, name)``)."""


class CommandError(Exception):
    """A command that could not finish for a reason outside the user's input (a child process failed, a wait ran
    out): ``reach-nnmpc`` prints the message as one line and exits 1."""
