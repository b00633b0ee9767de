"""The [serial] and [osc] config sections."""

from dataclasses import dataclass
from typing import Any, ClassVar

from device.config import ConfigError, Section, key
from device.outputs.channels import DEFAULT_CHANNELS, check_channels
from device.outputs.engines import NAME_STYLES
from device.outputs.wire import MAESTRO_MODELS
from device.outputs.wire import PROTOCOLS as SERIAL_PROTOCOLS

OSC_PROTOCOLS = ("vmc", "plain", "livelink")


def _check_name_table(value: Any, key: str) -> dict[str, str]:
    if not isinstance(value, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in value.items()
    ):
        raise ConfigError(key, value, 'a table of ARKit name = "receiver name" strings')
    return dict(value)


@dataclass(frozen=True)
class SerialSettings(Section):
    NAME: ClassVar[str] = "serial"
    DOC: ClassVar[str] = (
        "Servo controller on a serial port. See docs/serial-protocol.md.\n"
        "Channels: one [[serial.channels]] table per servo, e.g.\n"
        "  [[serial.channels]]\n"
        "  channel = 0            # servo output number (0..31)\n"
        '  source = "jawOpen"     # an ARKit weight, or pitch / yaw / roll (degrees)\n'
        "  min_us = 1000          # pulse range in microseconds; values are always clamped to it\n"
        "  max_us = 2000\n"
        "  neutral_us = 1000      # optional: default is the pulse for input 0\n"
        "  invert = false         # reverse the direction\n"
        "  input_min = 0.0        # optional input range: default 0..1 for a weight, -30..30\n"
        "  input_max = 1.0        #   degrees for a rotation; it maps onto min_us..max_us\n"
        "  deadband_us = 2.0      # ignore target changes smaller than this\n"
        "  slew_us_per_s = 4000.0 # maximum pulse change per second (0 = no limit)"
    )

    port: str | None = key(
        None,
        "serial port: a path (/dev/ttyACM0) or a pyserial URL (socket://host:port);\n"
        "unset = no serial output",
        optional=True,
    )
    protocol: str = key(
        "facear",
        "wire protocol: facear (our firmware frame), maestro (Pololu\n"
        "compact protocol), ssc32 (Lynxmotion ASCII)",
        choices=SERIAL_PROTOCOLS,
    )
    baudrate: int = key(
        115200, "baud rate (ignored by USB CDC ports)", minimum=300, maximum=4000000
    )
    maestro_model: str = key(
        "mini",
        "mini: Set Multiple Targets (0x9F) in one write; micro: the\n"
        "Micro Maestro 6, one Set Target (0x84) per channel",
        choices=MAESTRO_MODELS,
    )
    ssc32_time_ms: int = key(
        0, "SSC-32 group move time T in ms (0 = omit T: move at once)", minimum=0, maximum=65535
    )
    rate_hz: float = key(
        50.0,
        "frames per second, sent even while the pipeline is idle (slew,\nfailsafe)",
        minimum=1.0,
        maximum=500.0,
    )
    write_timeout_s: float = key(
        0.05, "a write that takes longer is dropped", minimum=0.001, maximum=5.0
    )
    failsafe_hold_s: float = key(
        0.5,
        "face lost (or no frame from the pipeline) this long: ease to\nneutral",
        minimum=0.0,
        maximum=60.0,
    )
    failsafe_ease_s: float = key(
        1.0, "seconds the failsafe takes to reach neutral", minimum=0.0, maximum=60.0
    )
    shutdown_s: float = key(
        0.5, "on stop, channels reach neutral within this many seconds", minimum=0.0, maximum=1.0
    )
    reconnect_min_s: float = key(
        0.2,
        "first retry delay after the port is lost or refuses to open",
        minimum=0.01,
        maximum=60.0,
    )
    reconnect_max_s: float = key(5.0, "retry delay doubles up to this", minimum=0.1, maximum=600.0)
    # the tables as given (check_channels parses them); channels.parse_channels -> ChannelSpecs
    channels: list[dict[str, Any]] = key(
        DEFAULT_CHANNELS, "the channel map (see above)", check=check_channels
    )


@dataclass(frozen=True)
class OscSettings(Section):
    NAME: ClassVar[str] = "osc"
    DOC: ClassVar[str] = (
        "Engines over UDP: VMC or plain OSC, or Unreal's Live Link Face packet. See docs/osc.md."
    )

    host: str | None = key(
        None, "receiver's host name or address; unset = no OSC output", optional=True
    )
    port: int = key(
        0,
        "receiver's UDP port (0 = the protocol's default: vmc 39539, plain 9000,\nlivelink 11111)",
        minimum=0,
        maximum=65535,
    )
    protocol: str = key(
        "vmc",
        "vmc (VSeeFace, VMagicMirror, Warudo...), plain (/facear/...),\n"
        "livelink (Unreal Live Link Face)",
        choices=OSC_PROTOCOLS,
    )
    names: str = key(
        "arkit",
        "blendshape names: arkit (jawOpen), pascal (JawOpen), lr\n(eyeBlink_L)",
        choices=NAME_STYLES,
    )
    name_table: dict[str, str] = key(
        {},
        'per-name overrides, e.g. { jawOpen = "A" }; "" = do not send',
        check=_check_name_table,
    )
    bundle: bool = key(True, "one OSC bundle per frame (false: one datagram per message)")
    livelink_subject: str = key("FaceAR", "Live Link subject name shown in Unreal")
    livelink_device_id: str | None = key(
        None,
        "Live Link device id (default: a UUID made from the host\nname)",
        optional=True,
    )
    livelink_fps: int = key(60, "frame rate of the Live Link frame time", minimum=1, maximum=240)
