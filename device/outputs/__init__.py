"""Outputs: servo pulses over serial (facear / maestro / ssc32) and weights to engines over
UDP (VMC, plain OSC, Unreal Live Link Face). Each output gets the newest Sample through a
one-slot mailbox and a writer thread of its own, so none can stall the pipeline."""

from typing import Any

from device.outputs.channels import ChannelSpec, parse_channels
from device.outputs.osc_out import OscOutput
from device.outputs.sample import Sample
from device.outputs.serial_out import SerialOutput
from device.outputs.worker import Output

__all__ = ["ChannelSpec", "OscOutput", "Output", "Sample", "SerialOutput", "build_outputs"]


def build_outputs(cfg: Any) -> list[Output]:
    """The outputs a validated config asks for: [serial] when serial.port is set, [osc] when
    osc.host is set."""
    outputs: list[Output] = []
    s = cfg["serial"]
    if s["port"]:
        outputs.append(
            SerialOutput(
                s["port"],
                parse_channels(s["channels"]),
                s["protocol"],
                baudrate=s["baudrate"],
                maestro_model=s["maestro_model"],
                ssc32_time_ms=s["ssc32_time_ms"],
                rate_hz=s["rate_hz"],
                write_timeout_s=s["write_timeout_s"],
                hold_s=s["failsafe_hold_s"],
                ease_s=s["failsafe_ease_s"],
                shutdown_s=s["shutdown_s"],
                reconnect_min_s=s["reconnect_min_s"],
                reconnect_max_s=s["reconnect_max_s"],
            )
        )
    o = cfg["osc"]
    if o["host"]:
        outputs.append(
            OscOutput(
                o["host"],
                o["port"] or None,
                o["protocol"],
                names=o["names"],
                name_table=o["name_table"],
                bundle=o["bundle"],
                mirror=cfg["tracking"]["mirror"],
                livelink_subject=o["livelink_subject"],
                livelink_device_id=o["livelink_device_id"],
                livelink_fps=o["livelink_fps"],
            )
        )
    return outputs
