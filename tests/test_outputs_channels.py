"""The channel map and its safety rules (pure code: no ports, no threads, no clock)."""

import math
import tomllib

import numpy as np
import pytest

from device.config import ConfigError
from device.outputs.channels import (
    ChannelMixer,
    ChannelSpec,
    check_channels,
    parse_channels,
    pulse_for,
)
from device.outputs.sample import Sample
from device.service import config

JAW = ChannelSpec(0, "jawOpen", 1000, 2000, slew_us_per_s=0, deadband_us=0)
YAW = ChannelSpec(1, "yaw", 1100, 1900, slew_us_per_s=0, deadband_us=0)


def face(t=0.0, **weights):
    rotation = weights.pop("rotation", (0.0, 0.0, 0.0))
    return Sample(0, t, True, weights, rotation)


def test_weight_maps_linearly_onto_the_pulse_range():
    assert pulse_for(JAW, 0.0) == 1000
    assert pulse_for(JAW, 0.5) == 1500
    assert pulse_for(JAW, 1.0) == 2000


def test_invert_reverses_the_direction():
    spec = ChannelSpec(0, "jawOpen", 1000, 2000, invert=True)
    assert pulse_for(spec, 0.0) == 2000 and pulse_for(spec, 1.0) == 1000
    assert spec.neutral == 2000  # neutral is the pulse for input 0


def test_rotation_uses_its_input_range_in_degrees():
    assert pulse_for(YAW, -30) == 1100
    assert pulse_for(YAW, 0) == 1500
    assert pulse_for(YAW, 15) == 1700
    assert YAW.neutral == 1500
    narrow = ChannelSpec(1, "pitch", 1000, 2000, input_min=-10, input_max=10)
    assert pulse_for(narrow, 5) == 1750


@pytest.mark.parametrize("value", [-5.0, 7.0, math.nan, math.inf, -math.inf, None, 1e308])
def test_bad_values_never_leave_the_range(value):
    for spec in (JAW, YAW, ChannelSpec(2, "eyeBlinkLeft", 1200, 1300, invert=True)):
        p = pulse_for(spec, value)
        assert spec.min_us <= p <= spec.max_us


def test_nan_none_and_missing_keys_give_neutral():
    neutral_jaw = ChannelSpec(0, "jawOpen", 1000, 2000, neutral_us=1200, slew_us_per_s=0)
    assert pulse_for(neutral_jaw, math.nan) == 1200
    mixer = ChannelMixer([neutral_jaw, YAW])
    cmd = mixer.update(
        0.0, Sample(0, 0, True, {"mouthSmileLeft": 1.0}, None)
    )  # no jaw, no rotation
    assert cmd.pulses == (1200, 1500)


def test_random_inputs_never_produce_an_out_of_range_pulse():
    rng = np.random.default_rng(1)
    specs = [
        ChannelSpec(0, "jawOpen", 1000, 2000, slew_us_per_s=3000, deadband_us=3),
        ChannelSpec(1, "yaw", 900, 2100, invert=True, slew_us_per_s=0),
        ChannelSpec(2, "eyeBlinkLeft", 1400, 1600, neutral_us=1450),
    ]
    mixer = ChannelMixer(specs, hold_s=0.1, ease_s=0.2)
    t = 0.0
    junk = [math.nan, math.inf, -1e9, 1e9, None, "x", True]
    for _ in range(3000):
        t += float(rng.uniform(0, 0.1))
        choice = rng.integers(0, 4)
        if choice == 0:
            sample = None
        elif choice == 1:
            sample = Sample(0, t, False)
        else:
            w = {"jawOpen": junk[rng.integers(0, len(junk))] if choice == 2 else rng.normal(0.5, 2)}
            sample = Sample(0, t, True, w, (0.0, float(rng.normal(0, 80)), 0.0))
        cmd = mixer.update(t, sample)
        for spec, p in zip(specs, cmd.pulses, strict=True):
            assert spec.min_us <= p <= spec.max_us


def test_slew_limits_the_pulse_rate():
    spec = ChannelSpec(0, "jawOpen", 1000, 2000, slew_us_per_s=1000, deadband_us=0)
    mixer = ChannelMixer([spec])
    mixer.update(0.0, face(jawOpen=0.0))
    times = (0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.1)
    p = [mixer.update(t, face(t, jawOpen=1.0)).pulses[0] for t in times]
    assert p == pytest.approx([1100, 1200, 1400, 1600, 1800, 2000, 2000])
    mixer.update(2.0, face(2.0, jawOpen=0.0))
    # a caller stalled for 3 s does not earn a 3-s slew step in one go
    assert mixer.update(5.0, face(5.0, jawOpen=0.0)).pulses[0] == pytest.approx(2000 - 2 * 250)


def test_deadband_ignores_small_changes():
    spec = ChannelSpec(0, "jawOpen", 1000, 2000, slew_us_per_s=0, deadband_us=10)
    mixer = ChannelMixer([spec])
    assert mixer.update(0.0, face(jawOpen=0.5)).pulses[0] == 1500
    assert mixer.update(0.02, face(jawOpen=0.505)).pulses[0] == 1500  # 5 us: ignored
    assert mixer.update(0.04, face(jawOpen=0.52)).pulses[0] == 1520  # 20 us: taken


def test_face_lost_holds_then_eases_to_neutral():
    mixer = ChannelMixer([JAW, YAW], hold_s=0.5, ease_s=1.0)
    cmd = mixer.update(0.0, face(jawOpen=1.0, rotation=(0, 30, 0)))
    assert cmd.pulses == (2000, 1900) and cmd.face and not cmd.failsafe
    lost = Sample(1, 0.1, False)
    cmd = mixer.update(0.1, lost)
    assert cmd.pulses == (2000, 1900) and not cmd.face and not cmd.failsafe  # holding
    assert mixer.update(0.5, None).pulses == (2000, 1900)
    cmd = mixer.update(0.6, None)  # hold over: easing starts from here
    assert cmd.failsafe
    mid = mixer.update(1.1, None).pulses
    assert mid == pytest.approx((1500, 1700))  # half-way after half the ease time
    assert mixer.update(1.6, None).pulses == pytest.approx((1000, 1500))
    assert mixer.update(5.0, None).pulses == pytest.approx((1000, 1500))
    cmd = mixer.update(5.1, face(5.1, jawOpen=0.5))  # the face is back
    assert cmd.pulses == (1500, 1500) and not cmd.failsafe


def test_pipeline_silence_is_a_failsafe_too():
    mixer = ChannelMixer([JAW], hold_s=0.3, ease_s=0.0)
    mixer.update(0.0, face(jawOpen=1.0))
    assert mixer.update(0.2, None).pulses == (2000,)
    cmd = mixer.update(0.4, None)
    assert cmd.failsafe and cmd.pulses == (1000,)


def test_before_any_face_channels_sit_at_neutral_in_failsafe():
    cmd = ChannelMixer([JAW, YAW]).update(0.0, None)
    assert cmd.pulses == (1000, 1500) and cmd.failsafe and not cmd.face


def test_calibrating_flag_follows_the_samples():
    mixer = ChannelMixer([JAW])
    cmd = mixer.update(0.0, Sample(0, 0, True, {}, None, calibrating=True))
    assert cmd.calibrating and cmd.pulses == (1000,)  # no weights yet: neutral


def test_shutdown_ramp_reaches_neutral_in_bounded_steps():
    mixer = ChannelMixer([JAW, YAW])
    mixer.update(0.0, face(jawOpen=1.0, rotation=(0, -30, 0)))
    ramp = list(mixer.shutdown_ramp(0.5, 0.02))
    assert len(ramp) == 25
    assert ramp[-1] == (1000, 1500)
    assert ramp[12] == pytest.approx((1000 + 1000 * 12 / 25, 1100 + 400 * 13 / 25))


# ---- config ----


def _cfg(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return config.load(p)


def test_channel_tables_from_toml(tmp_path):
    cfg = _cfg(
        tmp_path,
        """
[serial]
port = "loop://"
[[serial.channels]]
channel = 0
source = "jawOpen"
min_us = 1100
max_us = 1800
[[serial.channels]]
channel = 3
source = "roll"
input_min = -20
input_max = 20
invert = true
""",
    )
    specs = parse_channels(cfg.serial.channels)
    assert [s.channel for s in specs] == [0, 3]
    assert specs[0].min_us == 1100.0 and specs[1].invert and specs[1].input_range == (-20, 20)


@pytest.mark.parametrize(
    "table, key, expected",
    [
        ('channel = 0\nsource = "jawOpne"', "serial.channels[0].source", "ARKit blendshape name"),
        ('channel = 40\nsource = "jawOpen"', "serial.channels[0].channel", "[0, 31]"),
        ('source = "jawOpen"', "serial.channels[0].channel", "required"),
        (
            'channel = 0\nsource = "yaw"\nmin_us = 2000\nmax_us = 1000',
            "serial.channels[0].max_us",
            "more than min_us",
        ),
        (
            'channel = 0\nsource = "jawOpen"\nneutral_us = 2500',
            "serial.channels[0].neutral_us",
            "[min_us, max_us]",
        ),
        (
            'channel = 0\nsource = "jawOpen"\nmin_us = 50',
            "serial.channels[0].min_us",
            "[100, 4000]",
        ),
        ('channel = 0\nsource = "jawOpen"\nslew = 5', "serial.channels[0].slew", "slew_us_per_s"),
        ('channel = 0\nsource = "jawOpen"\ninvert = "yes"', "serial.channels[0].invert", "boolean"),
        (
            'channel = 0\nsource = "yaw"\ninput_min = 10\ninput_max = -10',
            "serial.channels[0].input_max",
            "more than input_min",
        ),
    ],
)
def test_bad_channel_tables_name_the_key(tmp_path, table, key, expected):
    with pytest.raises(ConfigError) as e:
        _cfg(tmp_path, f"[[serial.channels]]\n{table}\n")
    assert e.value.key == key
    assert expected in str(e.value)
    assert str(tmp_path / "c.toml") in str(e.value)


def test_duplicate_channel_numbers_are_refused():
    with pytest.raises(ConfigError, match=r"serial.channels\[1\].channel"):
        check_channels(
            [{"channel": 2, "source": "jawOpen"}, {"channel": 2, "source": "yaw"}],
            "serial.channels",
        )


def test_default_config_prints_valid_channel_tables():
    doc = tomllib.loads(config.default_toml())
    specs = parse_channels(doc["serial"]["channels"])
    assert [s.source for s in specs][:2] == ["jawOpen", "eyeBlinkLeft"]
    assert specs == parse_channels(config.load(None).serial.channels)


def test_serial_and_osc_keys_are_validated(tmp_path):
    with pytest.raises(ConfigError, match="serial.protocol"):
        _cfg(tmp_path, '[serial]\nprotocol = "dmx"\n')
    with pytest.raises(ConfigError, match="serial.shutdown_s"):
        _cfg(tmp_path, "[serial]\nshutdown_s = 3.0\n")  # bounded: the service stops in 2 s
    with pytest.raises(ConfigError, match="osc.name_table"):
        _cfg(tmp_path, "[osc]\nname_table = { jawOpen = 3 }\n")
    cfg = _cfg(tmp_path, '[osc]\nhost = "127.0.0.1"\nname_table = { jawOpen = "MouthOpen" }\n')
    assert cfg.osc.name_table == {"jawOpen": "MouthOpen"}
