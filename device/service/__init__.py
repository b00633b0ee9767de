"""The device's service: run loop, lifecycle, calibration, reload, status, control socket,
sd_notify."""
