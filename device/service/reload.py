"""A reload (SIGHUP): which config sections changed, the parts they need built beside the
running ones (prepare: nothing running is touched, so a failure keeps all of it), then swapped
into the run loop (apply_to_loop)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

from device.core.calibration import Calibration
from device.core.errors import CalibrationFileError
from device.core.frame import Camera
from device.outputs import OscOutput, SerialOutput
from device.outputs.worker import Output
from device.service.calibration import Calibrator, requirements_for
from device.service.config import Config
from device.service.loop import RunLoop
from device.service.take import TakeFailed
from device.tracking.pipeline import Pipeline

log = logging.getLogger("facear.run")


@dataclass(frozen=True)
class Builders:
    """How the service builds its parts from a config (tests pass their own)."""

    pipeline: Callable[[Config, Calibration | None], Pipeline]
    outputs: Callable[[Config], list[Output]]
    opener: Callable[[Config], Callable[[], Camera]]


@dataclass(frozen=True)
class ReloadPlan:
    changes: list[str]
    pipeline: Pipeline | None = None
    outputs: list[Output] | None = None
    opener: Callable[[], Camera] | None = None
    misfit: str | None = None  # why the calibration in use does not fit the new config


def prepare(
    old: Config, new: Config, changes: list[str], loop: RunLoop, build: Builders, where: str
) -> ReloadPlan:
    """Build the parts the change needs, without touching the running ones. `where`: the
    calibration in use, for its warnings."""
    pipeline = misfit = outputs = opener = None
    if {"tracking", "calibration"} & set(changes):
        current = loop.pipeline.calibration
        if current is not None:  # the rule of a start: one that does not fit is set aside
            try:
                for warning in current.check(requirements_for(new), where):
                    log.warning("%s", warning)
            except CalibrationFileError as e:
                misfit, current = str(e), None
        pipeline = build.pipeline(new, current)
    if {"serial", "osc", "tracking"} & set(changes):
        outputs = merge_outputs(old, new, changes, loop.outputs, build.outputs(new))
    if {"camera", "service"} & set(changes):
        opener = build.opener(new)
    return ReloadPlan(changes, pipeline, outputs, opener, misfit)


def merge_outputs(
    old: Config, new: Config, changes: list[str], running: list[Output], fresh: list[Output]
) -> list[Output]:
    """Fresh outputs for the sections that changed, the running ones for the others."""
    mirror = old.tracking.mirror != new.tracking.mirror
    osc_changed = "osc" in changes or mirror
    changed = {"serial": "serial" in changes, "osc": osc_changed}
    by_kind = {output_kind(o): o for o in running}
    merged: list[Output] = []
    for out in fresh:
        kind = output_kind(out)
        keep = by_kind.get(kind)
        merged.append(keep if keep is not None and not changed.get(kind, True) else out)
    return merged


def output_kind(output: Output) -> str:
    if isinstance(output, SerialOutput):
        return "serial"
    if isinstance(output, OscOutput):
        return "osc"
    return output.name


def apply_to_loop(loop: RunLoop, plan: ReloadPlan, new: Config, calibrator: Calibrator) -> None:
    """Swap the prepared parts in: the pipeline on the processing thread, outputs and the
    camera opener here."""
    if plan.misfit is not None:
        calibrator.drop_misfit(plan.misfit)
    if plan.pipeline is not None:
        pipeline = plan.pipeline
        calibrator.use_pipeline(pipeline)

        def swap() -> None:
            if loop.pipeline.take is not None:
                log.warning("the running calibration take ends with the reload")
                loop.report_take(TakeFailed("reload"))
            loop.pipeline = pipeline

        loop.call_soon(swap)
    if plan.outputs is not None:
        loop.replace_outputs(plan.outputs)
    if plan.opener is not None:
        loop.reopen.first = new.service.camera_reopen_min_s
        loop.reopen.last = new.service.camera_reopen_max_s
        if "camera" in plan.changes:
            loop.replace_camera(plan.opener)
