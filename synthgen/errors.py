"""The one exception type the command line turns into a one-line message."""


class SynthgenError(Exception):
    """A problem the user can fix (bad input, bad settings, a refused output directory).

    The CLI prints ``synthgen: error: <message>`` and exits non-zero without a traceback;
    anything else escaping is a bug in synthgen and keeps its traceback.
    """
