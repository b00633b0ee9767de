"""Flags shared by the commands that run the pipeline; flags override the config file."""

import argparse
from typing import Any

from device.core.profiles import PROFILES
from device.tracking.detect import DETECTORS
from device.tracking.landmarks import LANDMARKERS


def add_config_arg(
    p: argparse.ArgumentParser,
    what: str = "TOML config file (flags override it)",
    default: str | None = None,
) -> None:
    """The one --config flag every command that reads a config takes."""
    p.add_argument("--config", metavar="FILE", default=default, help=what)


def add_tracking_args(p: argparse.ArgumentParser, config_default: str | None = None) -> None:
    add_config_arg(p, default=config_default)
    p.add_argument("--profile", choices=PROFILES, help="seed = the paper's algorithm exactly")
    p.add_argument("--detector", choices=DETECTORS, help="face detector")
    p.add_argument("--landmarks", choices=LANDMARKERS, help="68-point landmark backend")
    p.add_argument(
        "--mirror",
        action="store_true",
        default=None,
        help="the camera is mirrored (selfie view): swap Left/Right names",
    )
    p.add_argument("--dlib-model", metavar="FILE", help="dlib 68-point shape predictor .dat")
    p.add_argument("--lbf-model", metavar="FILE", help="OpenCV FacemarkLBF lbfmodel.yaml")


def tracking_overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "tracking.profile": args.profile,
        "tracking.detector": args.detector,
        "tracking.landmarks": args.landmarks,
        "tracking.mirror": args.mirror,
        "tracking.dlib_model": args.dlib_model,
        "tracking.lbf_model": args.lbf_model,
    }
