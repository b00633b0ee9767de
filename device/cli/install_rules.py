"""70-facear.rules for `facear install-service`: the udev rules from their template and the
install options (--camera-name, --camera-id, --servo-id, --servo-serial, --button-name)."""

import re

from device.config import ConfigError

MAESTRO_IDS = ("1ffb", ("0089", "008a", "008b", "008c"))  # Micro 6, Mini 12, 18, 24


def usb_id(text: str, flag: str) -> tuple[str, str]:
    m = re.fullmatch(r"([0-9a-fA-F]{4}):([0-9a-fA-F]{4})", text)
    if not m:
        raise ConfigError(flag, text, "VID:PID as four hex digits each, e.g. 046d:0825")
    return m.group(1).lower(), m.group(2).lower()


def udev_value(text: str, flag: str) -> str:
    if not text or any(c in text for c in '"\\\n'):
        raise ConfigError(flag, text, "a name without quotes, backslashes or newlines")
    return text


def render_rules(
    template: str,
    camera_name: str | None = None,
    camera_id: tuple[str, str] | None = None,
    servo_id: tuple[str, str] | None = None,
    servo_serial: str | None = None,
    button_name: str | None = None,
) -> str:
    """70-facear.rules from its template and the install options."""
    if camera_name:
        cam_what, cam_match = (
            f'the V4L2 device named "{camera_name}"',
            f'ATTR{{name}}=="{camera_name}", ',
        )
    elif camera_id:
        cam_what = f"the USB camera {camera_id[0]}:{camera_id[1]}"
        cam_match = f'ENV{{ID_VENDOR_ID}}=="{camera_id[0]}", ENV{{ID_MODEL_ID}}=="{camera_id[1]}", '
    else:
        cam_what, cam_match = "the first capture node of a USB camera", 'ENV{ID_BUS}=="usb", '
    if servo_id:
        servo_what = f"USB {servo_id[0]}:{servo_id[1]}"
        servo_match = f'ENV{{ID_VENDOR_ID}}=="{servo_id[0]}", ENV{{ID_MODEL_ID}}=="{servo_id[1]}", '
    else:
        vendor, models = MAESTRO_IDS
        servo_what = f"a Pololu Maestro (USB {vendor}:{'|'.join(models)})"
        servo_match = f'ENV{{ID_VENDOR_ID}}=="{vendor}", ENV{{ID_MODEL_ID}}=="{"|".join(models)}", '
    if servo_serial:
        servo_what += f" with serial {servo_serial}"
        servo_match += f'ENV{{ID_SERIAL_SHORT}}=="{servo_serial}", '
    button = ""
    if button_name:
        button = (
            f'\n# the calibration button: the input device named "{button_name}"\n'
            f'SUBSYSTEM=="input", KERNEL=="event*", ATTRS{{name}}=="{button_name}", '
            'SYMLINK+="facear/button"\n'
        )
    return (
        template.replace("@CAMERA_WHAT@", cam_what)
        .replace("@CAMERA_MATCH@", cam_match)
        .replace("@SERVO_WHAT@", servo_what)
        .replace("@SERVO_MATCH@", servo_match)
        .replace("@BUTTON_RULE@", button)
    )
