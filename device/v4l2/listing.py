"""What the V4L2 nodes of this machine offer (for `facear cameras`)."""

from dataclasses import dataclass, field

from device.v4l2.formats import BY_CODE
from device.v4l2.node import (
    ControlInfo,
    FormatDesc,
    IntervalRange,
    SizeRange,
    V4L2Error,
    VideoNode,
    node_names,
    open_error,
)


@dataclass
class FormatOffer:
    desc: FormatDesc
    sizes: list[tuple[SizeRange, list[IntervalRange]]]

    @property
    def readable(self) -> bool:
        """Can FaceAR take a grey image from it?"""
        return self.desc.code in BY_CODE


@dataclass
class DeviceInfo:
    path: str
    card: str = ""
    driver: str = ""
    bus_info: str = ""
    kinds: list[str] = field(default_factory=list)
    capture: bool = False
    formats: list[FormatOffer] = field(default_factory=list)
    controls: list[ControlInfo] = field(default_factory=list)
    error: str | None = None  # why it could not be queried

    def to_json(self) -> dict:
        return {
            "path": self.path,
            "card": self.card,
            "driver": self.driver,
            "bus_info": self.bus_info,
            "kinds": self.kinds,
            "capture": self.capture,
            "error": self.error,
            "formats": [
                {
                    "fourcc": f.desc.fourcc.strip(),
                    "description": f.desc.description,
                    "compressed": f.desc.compressed,
                    "readable": f.readable,
                    "sizes": [
                        {
                            "size": str(s),
                            "width": s.min_width,
                            "height": s.min_height,
                            "discrete": s.discrete,
                            "fps": [{"min": i.min_fps, "max": i.max_fps} for i in ivals],
                        }
                        for s, ivals in f.sizes
                    ],
                }
                for f in self.formats
            ],
            "controls": [
                {
                    "key": c.key,
                    "name": c.name,
                    "id": c.id,
                    "type": c.type_name,
                    "min": c.minimum,
                    "max": c.maximum,
                    "step": c.step,
                    "default": c.default,
                    "flags": c.flags,
                    "menu": c.menu,
                }
                for c in self.controls
            ],
        }


def query_device(path: str, with_controls: bool = False) -> DeviceInfo:
    """Identity, formats, sizes and rates of one node (errors recorded, not raised)."""
    info = DeviceInfo(path)
    try:
        with VideoNode(path) as node:
            cap = node.cap
            info.card, info.driver, info.bus_info = cap.card, cap.driver, cap.bus_info
            info.kinds = cap.kinds()
            info.capture = cap.is_capture
            if cap.is_capture:
                for desc in node.formats():
                    sizes = []
                    for size in node.frame_sizes(desc.code):
                        w, h = size.min_width, size.min_height
                        if not size.discrete:
                            w, h = size.max_width, size.max_height
                        sizes.append((size, node.frame_intervals(desc.code, w, h)))
                    info.formats.append(FormatOffer(desc, sizes))
            if with_controls:
                info.controls = node.controls()
    except V4L2Error as e:
        info.error = str(e).removeprefix(f"{path}: ")
    except OSError as e:
        info.error = str(open_error(path, e)).removeprefix(f"{path}: ")
    return info


def list_devices(paths: list[str] | None = None, with_controls: bool = False) -> list[DeviceInfo]:
    """Every /dev/video* node (or the given ones), queried."""
    return [query_device(p, with_controls) for p in (paths or node_names())]


def format_device(info: DeviceInfo, controls: bool = False) -> str:
    """`info` as `facear cameras` lists it: the node, then each format with its sizes and
    rates (readable ones marked *), then its controls if asked."""
    if info.error:
        return f"{info.path}: {info.error}"
    head = (
        f"{info.path}: {info.card} (driver {info.driver}, {info.bus_info}): {', '.join(info.kinds)}"
    )
    lines = [head]
    if info.capture and not info.formats:
        lines.append("    no pixel formats listed")
    for f in info.formats:
        mark = "*" if f.readable else " "
        extra = " (compressed)" if f.desc.compressed else ""
        lines.append(f"  {mark} {f.desc.fourcc.strip():4} {f.desc.description}{extra}")
        for size, intervals in f.sizes:
            rates = ", ".join(str(i) for i in intervals)
            lines.append(f"        {size}" + (f": {rates} fps" if rates else ""))
    if controls:
        if info.controls:
            lines.append("    controls:")
        for c in info.controls:
            lines.append(f"      {c.key:28} {c.describe()}")
    return "\n".join(lines)
