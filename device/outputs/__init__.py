"""Outputs: servo pulses over serial (facear / maestro / ssc32) and weights to engines over
UDP (VMC, plain OSC, Unreal Live Link Face). Each output gets the newest Sample through a
one-slot mailbox and a writer thread of its own, so none can stall the pipeline."""

from device.outputs.channels import ChannelSpec, parse_channels
from device.outputs.osc_out import OscOutput
from device.outputs.sample import Sample
from device.outputs.serial_out import SerialOutput
from device.outputs.settings import OscSettings, SerialSettings
from device.outputs.worker import Output

__all__ = [
    "ChannelSpec",
    "OscOutput",
    "Output",
    "Sample",
    "SerialOutput",
    "build_outputs",
    "parse_channels",
]


def build_outputs(serial: SerialSettings, osc: OscSettings, mirror: bool) -> list[Output]:
    """The outputs the sections ask for: [serial] when serial.port is set, [osc] when
    osc.host is set (`mirror`: tracking.mirror, which swaps the engines' Left/Right)."""
    outputs: list[Output] = []
    if serial.port:
        outputs.append(SerialOutput(serial))
    if osc.host:
        outputs.append(OscOutput(osc, mirror))
    return outputs
