"""Errors a user sees, each with the exit status the CLI returns for it (a config that is not
accepted: device.config.ConfigError, exit status 78)."""


class FaceARError(Exception):
    """An error with a message meant for the user (no traceback) and an exit status."""

    exit_code = 1


class InputError(FaceARError):
    """An input file, folder or device that cannot be read."""

    exit_code = 2


class ModelError(FaceARError):
    """A detector or landmark model that is missing, unreadable or wrong."""

    exit_code = 3


class CalibrationFileError(FaceARError):
    """A calibration file that is corrupt, truncated, of another schema or another profile."""

    exit_code = 4
