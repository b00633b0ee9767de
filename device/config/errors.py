"""ConfigError: a config key or command-line value that is not accepted."""

import reprlib

# A value in a message is shown cut short: a hostile config's megabyte string or deep table
# must not become a megabyte message (or a RecursionError in repr).
_SHORT = reprlib.Repr()
_SHORT.maxstring = _SHORT.maxother = 200
_SHORT.maxlevel = 3
_SHORT.maxlist = _SHORT.maxtuple = _SHORT.maxdict = _SHORT.maxset = 12


class ConfigError(ValueError):
    """A config key or command-line value that is not accepted (EX_CONFIG). It lives here,
    not beside device.core.errors.FaceARError, because device.config imports nothing else
    of the device; the CLI gives it the same treatment (its message, exit status 78)."""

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
