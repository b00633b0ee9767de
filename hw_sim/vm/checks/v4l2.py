"""Guest checks of the V4L2 camera layer against the kernel's vivid driver.

/dev/video0 is vivid's capture node, /dev/video1 its video output node (see KERNEL_MODULES).
Each check imports device.v4l2 (numpy, no OpenCV) inside the function; tests/test_v4l2_vm.py
asserts on what they return.
"""

from itertools import pairwise
from typing import Any

from ..registry import guest_check

CAPTURE = "/dev/video0"
OUTPUT = "/dev/video1"
# formats vivid offers whose grey image comes from a different memory layout
FORMATS = ("YUYV", "UYVY", "GREY", "NV12", "YU12", "RGB3")
FAST_FRAMES = 150  # the fast consumer's frames: some 6 s at vivid's 25 fps
REOPEN_GUARD_S = 120.0  # vivid reconnects once released; this only guards against a hang


def _profile(gray, bands: int = 32) -> list[float]:
    """Mean luma of `bands` vertical strips across the middle rows (vivid's colour bars)."""
    h, w = gray.shape
    rows = gray[h // 2 - h // 8 : h // 2 + h // 8].astype(float)
    return [
        round(float(rows[:, i * w // bands : (i + 1) * w // bands].mean()), 1) for i in range(bands)
    ]


def _frames(cam, n: int) -> list:
    out = []
    for frame in cam.frames():
        out.append(frame)
        if len(out) == n:
            break
    return out


@guest_check("v4l2_formats", modules=("vivid",), timeout_s=180)
def formats(ctx) -> dict:
    """Negotiate several pixel formats; capture from each; list the nodes like `facear cameras`."""
    import time

    from device.v4l2 import CaptureSettings, V4L2Camera
    from device.v4l2.listing import format_device, list_devices

    infos = list_devices()
    listing = "\n".join(format_device(i) for i in infos)
    ctx.log(f"{len(infos)} nodes; {CAPTURE} offers {len(infos[0].formats) if infos else 0} formats")
    offered = [f.desc.fourcc.strip() for f in infos[0].formats] if infos else []
    per_format = {}
    for name in FORMATS:
        if name not in offered:
            continue
        with V4L2Camera(CAPTURE, CaptureSettings(640, 480, 30, pixel_format=name)) as cam:
            frames = _frames(cam, 6)
            now = time.monotonic()
            per_format[name] = {
                "chosen": str(cam.format),
                "fps": cam.fps,
                "bytesperline": cam.format.bytesperline,
                "shape": list(frames[-1].gray.shape),
                "dtype": str(frames[-1].gray.dtype),
                "contiguous": bool(frames[-1].gray.flags["C_CONTIGUOUS"]),
                "seqs": [f.seq for f in frames],
                "timestamps": [f.timestamp for f in frames],
                "age_of_last_s": now - frames[-1].timestamp,
                "mean": float(frames[-1].gray.mean()),
                "profile": _profile(frames[-1].gray),
                "stats": cam.stats(),
            }
        ctx.log(
            f"{name}: {per_format[name]['chosen']} @ {per_format[name]['fps']} fps, "
            f"seqs {per_format[name]['seqs']}, mean {per_format[name]['mean']:.1f}"
        )
    with V4L2Camera(CAPTURE, CaptureSettings(640, 480, 30)) as cam:
        auto = {"chosen": str(cam.format), "fps": cam.fps}
    ctx.log(f"auto: {auto}")
    import sys

    return {
        "cv2_imported": "cv2" in sys.modules,
        "listing": listing,
        "offered": offered,
        "per_format": per_format,
        "auto": auto,
        "nodes": [i.to_json() for i in infos],
    }


def _colour_profile(bgr, bands: int = 8) -> list[list[float]]:
    """Mean B, G, R of `bands` vertical strips across the middle rows (vivid's 8 bars)."""
    h, w = bgr.shape[:2]
    rows = bgr[h // 2 - h // 8 : h // 2 + h // 8].astype(float)
    strips = (rows[:, i * w // bands + 8 : (i + 1) * w // bands - 8] for i in range(bands))
    return [[round(float(v), 1) for v in s.mean(axis=(0, 1))] for s in strips]


@guest_check("v4l2_colour", modules=("vivid",), timeout_s=180)
def colour(ctx) -> dict:
    """Capture in colour (CaptureSettings.color, as the mesh backend's config asks) from
    formats of different layouts; a grey format gives no colour."""
    from device.v4l2 import CaptureSettings, V4L2Camera

    per_format = {}
    for name in ("YUYV", "NV12", "YU12", "RGB3", "GREY"):
        try:
            cam = V4L2Camera(CAPTURE, CaptureSettings(640, 480, 30, pixel_format=name, color=True))
        except Exception as e:  # noqa: BLE001 - a format this vivid lacks: reported, not fatal
            ctx.log(f"{name}: {e}")
            continue
        with cam:
            frame = _frames(cam, 3)[-1]
        c = frame.color
        per_format[name] = {
            "gray_shape": list(frame.gray.shape),
            "color_shape": None if c is None else list(c.shape),
            "color_dtype": None if c is None else str(c.dtype),
            "bars": None if c is None else _colour_profile(c),
        }
        ctx.log(f"{name}: {per_format[name]}")
    return {"per_format": per_format}


@guest_check("v4l2_stream", modules=("vivid",), timeout_s=180)
def stream(ctx) -> dict:
    """Capture rate with a fast consumer; freshness and drop counting with a slow one."""
    import time

    from device.v4l2 import CaptureSettings, V4L2Camera

    out: dict[str, Any] = {}
    with V4L2Camera(CAPTURE, CaptureSettings(640, 480, 30, pixel_format="YUYV")) as cam:
        out["mode"] = f"{cam.format} @ {cam.fps:g} fps, {len(cam._buffers or ())} buffers"
        first = time.monotonic()
        frames = []
        for frame in cam.frames():  # a count, not a wall time: load leaves the count alone
            frames.append((frame.seq, frame.timestamp))
            if len(frames) == FAST_FRAMES:
                break
        wall = time.monotonic() - first
        span = frames[-1][1] - frames[0][1]
        out["fast"] = {
            "frames": len(frames),
            "wall_s": wall,
            "driver_span_s": span,
            "rate_fps": (len(frames) - 1) / span if span > 0 else 0.0,
            "seq_first": frames[0][0],
            "seq_last": frames[-1][0],
            "seqs_increasing": all(b[0] > a[0] for a, b in pairwise(frames)),
            "timestamps_increasing": all(b[1] > a[1] for a, b in pairwise(frames)),
            "stats": cam.stats(),
        }
        ctx.log(
            f"fast consumer: {out['fast']['frames']} frames in {wall:.2f} s, "
            f"{out['fast']['rate_fps']:.1f} fps by driver timestamps, stats {cam.stats()}"
        )
        before = cam.stats()
        ages, seqs = [], []
        for frame in cam.frames():
            ages.append(time.monotonic() - frame.timestamp)
            seqs.append(frame.seq)
            if len(seqs) == 10:
                break
            time.sleep(0.4)  # a consumer far slower than the camera (10 frame intervals)
        after = cam.stats()
        out["slow"] = {
            "seqs": seqs,
            "ages_s": ages,
            "interval_s": float(cam.interval or 0),
            "dropped": after["dropped"] - before["dropped"],
            "drained": after["drained"] - before["drained"],
            "gap_total": sum(b - a - 1 for a, b in pairwise(seqs)),
        }
        ctx.log(
            f"slow consumer: seqs {seqs}, max age {max(ages) * 1000:.0f} ms, dropped "
            f"{out['slow']['dropped']}, drained {out['slow']['drained']}"
        )
    return out


@guest_check("v4l2_controls_and_errors", modules=("vivid",), timeout_s=180)
def controls_and_errors(ctx) -> dict:
    """Change controls and read them back (and see the image change); the errors a user meets."""
    from device.v4l2 import CaptureSettings, V4L2Camera, V4L2Error

    out: dict = {"errors": {}}
    with V4L2Camera(CAPTURE, CaptureSettings(640, 480, 30, pixel_format="YUYV")) as cam:
        controls = cam.controls()
        out["controls"] = {c.key: c.describe() for c in controls}
        brightness = cam.find_control("brightness")
        out["brightness_range"] = [brightness.minimum, brightness.maximum, brightness.default]
        cam.set_control("brightness", brightness.default)
        dark = _frames(cam, 3)[-1].gray.mean()
        out["brightness_set"] = cam.set_control("brightness", 200)
        out["brightness_read"] = cam.get_control("brightness")
        bright = _frames(cam, 3)[-1].gray.mean()
        out["mean_at_default"], out["mean_at_200"] = float(dark), float(bright)
        out["contrast_read"] = cam.set_control("contrast", 100)
        if "gain_automatic" in out["controls"]:  # gain is the driver's while autogain is on
            cam.set_control("gain_automatic", 0)
        out["gain_read"] = cam.set_control("gain", 42)
        try:
            cam.set_control("brightness", brightness.maximum + 1)
        except V4L2Error as e:
            out["errors"]["out_of_range"] = str(e)
        try:
            cam.set_control("no such control", 1)
        except V4L2Error as e:
            out["errors"]["unknown_control"] = str(e)[:300]
        # a second opener while this one streams: busy
        try:
            V4L2Camera(CAPTURE, CaptureSettings(640, 480, 30)).close()
        except V4L2Error as e:
            out["errors"]["busy"] = str(e)
    ctx.log(
        f"brightness {out['brightness_set']} read back {out['brightness_read']}: mean "
        f"{out['mean_at_default']:.1f} -> {out['mean_at_200']:.1f}"
    )
    for label, path, settings in (
        ("absent", "/dev/video9", CaptureSettings()),
        ("not_capture", OUTPUT, CaptureSettings()),
        ("no_such_format", CAPTURE, CaptureSettings(pixel_format="MJPG")),
    ):
        try:
            V4L2Camera(path, settings).close()
        except V4L2Error as e:
            out["errors"][label] = str(e)
    for label, text in out["errors"].items():
        ctx.log(f"error {label}: {text[:160]}")
    return out


@guest_check("v4l2_disconnect", modules=("vivid",), timeout_s=240)
def disconnect(ctx) -> dict:
    """Open/close cycles leak nothing; vivid's Disconnect control mid-stream raises
    CameraLost; the process goes on and reopens the camera once vivid reconnects."""
    import threading
    import time

    from device.core.frame import CameraLost
    from device.core.retry import Backoff
    from device.v4l2 import CaptureSettings, V4L2Camera, V4L2Error, VideoNode

    from ..guestlib import mappings, open_fds

    settings = CaptureSettings(320, 180, 30, pixel_format="YUYV")
    out: dict = {}
    with V4L2Camera(CAPTURE, settings) as cam:  # warm up imports and the driver once
        _frames(cam, 2)
    base_fds, base_maps = open_fds(), mappings(CAPTURE)
    cycles = 10
    for _ in range(cycles):
        cam = V4L2Camera(CAPTURE, settings)
        _frames(cam, 2)
        cam.close()
    out["cycles"] = cycles
    out["fds_before"], out["fds_after_cycles"] = len(base_fds), len(open_fds())
    out["maps_before"], out["maps_after_cycles"] = len(base_maps), len(mappings(CAPTURE))

    # close() from another thread while frames() waits (the service's stop() does that)
    cam = V4L2Camera(CAPTURE, settings)
    got, errors = [], []

    def consume() -> None:
        try:
            for frame in cam.frames():
                got.append(frame.seq)
        except Exception as e:  # noqa: BLE001 - reported to the host
            errors.append(repr(e))

    reader = threading.Thread(target=consume)
    reader.start()
    time.sleep(1.0)
    closed_at = time.monotonic()
    cam.close()
    reader.join(5.0)
    out["threaded_close"] = {
        "frames": len(got),
        "reader_ended": not reader.is_alive(),
        "errors": errors,
        "close_s": time.monotonic() - closed_at,
        "closed": cam.closed,
        "fds": len(open_fds()),
        "maps": len(mappings(CAPTURE)),
    }
    ctx.log(f"close() from another thread: {out['threaded_close']}")

    cam = V4L2Camera(CAPTURE, settings)
    out["maps_while_open"] = len(mappings(CAPTURE))
    frames, lost, pressed_at = [], None, []

    def press() -> None:  # from a second descriptor, as another program would
        with VideoNode(CAPTURE) as node:
            cid = next(c.id for c in node.controls() if c.name.lower() == "disconnect")
            pressed_at.append(time.monotonic())
            node.set_control(cid, 1)

    presser = None
    try:
        for frame in cam.frames():
            frames.append(frame.seq)
            if len(frames) == 5:
                presser = threading.Thread(target=press)
                presser.start()
            if len(frames) > 500:
                break
    except CameraLost as e:
        lost = str(e)
        out["lost_after_s"] = time.monotonic() - pressed_at[0] if pressed_at else None
    if presser is not None:
        presser.join()
    out["frames_before_loss"] = len(frames)
    out["camera_lost"] = lost
    out["camera_closed_itself"] = cam._node is None
    cam.close()  # a second close is harmless
    out["fds_after_loss"], out["maps_after_loss"] = len(open_fds()), len(mappings(CAPTURE))
    out["fd_targets_leaked"] = sorted(set(open_fds()) - set(base_fds))
    ctx.log(f"CameraLost after {out['frames_before_loss']} frames: {lost}")
    # vivid "reconnects" once its last user has closed the node, as a replugged camera comes
    # back: reopening works only if CameraLost released everything. Reopen with a backoff.
    reopened, attempts = None, []
    backoff, guard = Backoff(0.2, 2.0), time.monotonic() + REOPEN_GUARD_S
    while reopened is None and time.monotonic() < guard:
        try:
            with V4L2Camera(CAPTURE, settings) as cam:
                reopened = [f.seq for f in _frames(cam, 3)]
        except V4L2Error as e:
            attempts.append(str(e))
            time.sleep(backoff.delay)
            backoff.grow()
    out["reopen_attempts_failed"] = attempts
    out["after_reopen_seqs"] = reopened
    ctx.log(f"reopened after {len(attempts)} failed attempts: frames {reopened}")
    if reopened is None:  # leave the driver usable for the checks after this one
        ctx.reload_module("vivid")
    out["fds_end"], out["maps_end"] = len(open_fds()), len(mappings(CAPTURE))
    return out


@guest_check("v4l2_track", modules=("vivid",), timeout_s=420)
def track(ctx) -> dict:
    """`facear track /dev/video0` runs the whole pipeline on the V4L2 camera (imports
    OpenCV and dlib: the slow one, last)."""
    import json
    import subprocess
    import sys
    import time

    out_file = ctx.results / "track.jsonl"
    started = time.monotonic()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "device",
            "track",
            CAPTURE,
            "--max-frames",
            "3",
            "--calibrate-frames",
            "2",
            "--out",
            str(out_file),
        ],
        capture_output=True,
        text=True,
        timeout=400,
    )
    records = (
        [json.loads(line) for line in out_file.read_text().splitlines()]
        if (out_file.exists())
        else []
    )
    ctx.log(
        f"facear track exit {proc.returncode}, {len(records)} records in "
        f"{time.monotonic() - started:.1f} s"
    )
    return {
        "returncode": proc.returncode,
        "stderr": proc.stderr[-3000:],
        "records": [{k: r.get(k) for k in ("frame", "t", "face")} for r in records],
        "seconds": time.monotonic() - started,
    }
