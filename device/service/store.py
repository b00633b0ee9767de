"""The persisted calibration (service.state_dir / service.calibration_file)."""

from __future__ import annotations

import contextlib
import logging
import os
from datetime import UTC, datetime
from pathlib import Path

from device.core.calibration import Calibration, Requirements, load_calibration, stale_temp_files
from device.core.errors import CalibrationFileError

log = logging.getLogger("facear.run")


class CalibrationStore:
    """The persisted calibration: one JSON file in the state folder, written atomically
    (temp file, fsync, rename, fsync of the folder). A file that is corrupt, truncated, of
    another schema or does not fit the profile is reported once and moved aside to
    NAME.rejected-TIMESTAMP (never deleted; the next start does not meet it again); temp
    files of a save that was killed are removed."""

    def __init__(self, folder: Path | None, name: str = "calibration.json") -> None:
        self.path = folder / name if folder is not None else None
        self.error: str | None = None  # why the last load or save failed
        self.saved_at: str | None = None
        self.rejected: Path | None = None  # where the last rejected file was moved

    def load(self, requirements: Requirements) -> Calibration | None:
        if self.path is None:
            return None
        for leftover in stale_temp_files(self.path):
            log.warning("removing %s (left by a save that did not finish)", leftover)
            with contextlib.suppress(OSError):
                leftover.unlink()
        if not self.path.exists():
            log.info("no saved calibration at %s", self.path)
            return None
        try:
            calibration = load_calibration(self.path, requirements)
        except CalibrationFileError as e:
            self.reject(str(e))
            return None
        log.info("calibration loaded from %s (%s)", self.path, calibration.created)
        return calibration

    def reject(self, why: str) -> None:
        """Report a saved file that cannot be used (one line) and move it aside."""
        self.error = why
        try:
            self.rejected = self._move_aside(f"rejected-{datetime.now(UTC):%Y%m%dT%H%M%SZ}")
        except OSError as e:
            log.warning(
                "ignoring the saved calibration: %s (could not move it aside: %s)",
                why,
                e.strerror or e,
            )
            return
        moved = f"; moved to {self.rejected}" if self.rejected else ""
        log.warning("ignoring the saved calibration: %s%s", why, moved)

    def _move_aside(self, suffix: str) -> Path | None:
        if self.path is None or not self.path.exists():
            return None
        aside = self.path.with_name(f"{self.path.name}.{suffix}")
        n = 1
        while aside.exists():  # two rejections in one second: keep both
            n += 1
            aside = self.path.with_name(f"{self.path.name}.{suffix}-{n}")
        os.replace(self.path, aside)
        return aside

    def set_aside(self) -> Path | None:
        """Move the saved file to NAME.previous (a reset keeps the person's last take)."""
        if self.path is None or not self.path.exists():
            return None
        previous = self.path.with_name(self.path.name + ".previous")
        os.replace(self.path, previous)
        self.saved_at = None
        log.info("saved calibration moved to %s", previous)
        return previous

    def save(self, calibration: Calibration) -> bool:
        if self.path is None:
            return False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            calibration.save(self.path)
        except OSError as e:
            self.error = f"{self.path}: {e.strerror or e}"
            self.rejected = None  # the error shown is this one
            log.error("calibration not saved: %s", self.error)
            return False
        self.error = None
        self.saved_at = calibration.created
        log.info("calibration saved to %s", self.path)
        return True
