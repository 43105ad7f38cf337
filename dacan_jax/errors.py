"""The two ways a command of the project fails on purpose, each reported in one line."""


class UsageError(Exception):
    """A bad value on the command line or in the config: reported in one line, exit code 2."""


class RunFailed(Exception):
    """The run could not go on (a non-finite learner, an engine that keeps failing, a final
    checkpoint that could not be written): reported in one line, exit code 1."""
