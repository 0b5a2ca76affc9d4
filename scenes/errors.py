"""Errors caused by what the user gave us. The CLI turns any of them into one line and exit 2."""


class UserError(ValueError):
    """Bad input: a file, key, flag or value that the user can fix."""


class SceneError(UserError):
    """A scene file (or a mesh it names) is malformed.

    The message reads ``<file>: <key path>: <what is wrong, and what would be valid>``.
    """

    def __init__(self, file, key: str, message: str):
        self.file, self.key = str(file), key
        super().__init__(f"{file}: {key}: {message}" if key else f"{file}: {message}")
