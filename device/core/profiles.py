"""Profiles: how smoothed landmarks become weights and head rotation.

`seed` is the paper's algorithm exactly (seed_profile), `default` goes beyond it
(default_profile). A profile owns its smoothing, its feature definitions, how a calibration
take becomes a Calibration, and the solver (the interface: profile_types.Profile).
"""

from device.core.calibration import Requirements
from device.core.default_profile import DefaultProfile, MeshDefaultProfile, ProfileSettings
from device.core.profile_types import Profile
from device.core.seed_profile import SeedProfile

PROFILES = ("seed", "default")


def profile_class(name: str, landmarks: str) -> type[SeedProfile] | type[DefaultProfile]:
    """The profile `name` on the `landmarks` backend: the default profile measures the
    mesh's own features on the mesh, the 68 points' otherwise."""
    if name == "seed":
        return SeedProfile
    if name == "default":
        return MeshDefaultProfile if landmarks == "mesh" else DefaultProfile
    raise ValueError(f"unknown profile {name!r}; expected one of {', '.join(PROFILES)}")


def requirements(profile: str, landmarks: str) -> Requirements:
    """What a calibration file must hold for `profile` tracking with the `landmarks`
    backend (checked at load time: calibration.load_calibration)."""
    cls = profile_class(profile, landmarks)
    return Requirements(profile, cls.shapes, cls.needs_neutral, landmarks)


def make_profile(
    name: str,
    mirror: bool = False,
    settings: ProfileSettings | None = None,
    landmarks: str = "dlib",
) -> Profile:
    cls = profile_class(name, landmarks)
    if issubclass(cls, DefaultProfile):
        return cls(mirror, settings)
    return SeedProfile(mirror)
