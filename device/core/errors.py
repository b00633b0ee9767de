"""Errors a user sees, each with the exit status the CLI returns for it."""

import reprlib

# A value in a message is shown cut short: a hostile config's megabyte string or deep table
# must not become a megabyte message (or a RecursionError in repr).
_SHORT = reprlib.Repr()
_SHORT.maxstring = _SHORT.maxother = 200
_SHORT.maxlevel = 3
_SHORT.maxlist = _SHORT.maxtuple = _SHORT.maxdict = _SHORT.maxset = 12


class FaceARError(Exception):
    """An error with a message meant for the user (no traceback) and an exit status."""

    exit_code = 1


class InputError(FaceARError):
    """An input file, folder or device that cannot be read."""

    exit_code = 2


class ModelError(FaceARError):
    """A detector or landmark model that is missing, unreadable or wrong."""

    exit_code = 3


class ConfigError(FaceARError):
    """A config key or command-line value that is not accepted (EX_CONFIG)."""

    exit_code = 78

    def __init__(
        self, key: str, value: object, accepted: str, where: str = "", text: str | None = None
    ) -> None:
        """`text` replaces the "KEY = VALUE is not accepted" wording where that reads oddly
        (an unknown section has no value); `where` still comes first."""
        place = f"{where}: " if where else ""
        super().__init__(
            place + (text or f"{key} = {_SHORT.repr(value)} is not accepted; expected {accepted}")
        )
        self.key = key
        self.value = value
        self.accepted = accepted


class CalibrationFileError(FaceARError):
    """A calibration file that is corrupt, truncated, of another schema or another profile."""

    exit_code = 4
