"""User-facing errors.

Raise :class:`UserInputError` for anything the user can fix (a missing file, a column, a key, an implausible
value). The CLI turns it into a one-line message and exit code 2, with no traceback. Programming errors are
left as ordinary exceptions.
"""

from __future__ import annotations


class UserInputError(Exception):
    """Bad input that the user can fix.

    Parameters
    ----------
    message : str
        What is wrong and what was expected; runs of white space (newlines included) become one space.
    path : str or os.PathLike, optional
        The file concerned; prefixed to the message.
    key : str, optional
        The column, channel or key concerned; named in the message.
    """

    exit_code = 2

    def __init__(self, message: str, *, path=None, key: str | None = None):
        self.path = None if path is None else str(path)
        self.key = key
        # one line, whatever a library's message it quotes looks like (pyarrow's span several)
        message = " ".join(str(message).split())
        self.detail = message
        parts = []
        if self.path is not None:
            parts.append(self.path)
        if key is not None:
            parts.append(f"[{key}]")
        prefix = " ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)
