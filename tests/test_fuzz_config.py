"""Fuzz: config TOML and calibration JSON. Any file gives a valid result or the documented
error naming the file (ConfigError, exit 78; CalibrationFileError, exit 4), nothing else,
within 2 s and 500 MB; nesting and size over the limits are those errors, in `config
--check` without a traceback, and a SIGHUP with such a config keeps the running one."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fuzz_budget import Budget  # noqa: E402
from hypothesis import example, given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from device.config import ConfigError, toml_depth  # noqa: E402
from device.core import calibration as calib  # noqa: E402
from device.core.calibration import Calibration  # noqa: E402
from device.core.errors import CalibrationFileError  # noqa: E402
from device.core.profile_types import Measurement  # noqa: E402
from device.core.profiles import make_profile, requirements  # noqa: E402
from device.service import config  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
budget = Budget()


@pytest.fixture(scope="module", autouse=True)
def report():
    yield
    print("\n" + budget.table())


# ---------------------------------------------------------------- TOML


def toml_value(v) -> str:
    """A value as TOML text (inline tables for dicts)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string, or (a lone surrogate) invalid TOML
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


scalars = st.one_of(
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(),
    st.text(max_size=40),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=20,
)
SECTION_NAMES = sorted(sec.NAME for sec in config.SECTIONS)
KEYS = {sec.NAME: [k.name for k in sec.config_keys()] for sec in config.SECTIONS}


@st.composite
def documents(draw) -> str:
    """Real sections and keys with any value, unknown ones, and the default file mutated."""
    kind = draw(st.sampled_from(["tables", "default-mutated", "text", "deep"]))
    if kind == "text":
        toml_chars = st.sampled_from(list("[]{}=\"'.,#\n ab1-_tf"))
        return draw(st.text(alphabet=toml_chars, max_size=300) | st.text(max_size=300))
    if kind == "deep":
        n = draw(st.integers(0, 5000))
        form = draw(st.sampled_from(["array", "inline", "dotted", "header", "array-of-tables"]))
        return {
            "array": "[tracking]\nx = " + "[" * n + "]" * n,
            "inline": "[tracking]\nx = " + "{a = " * n + "1" + "}" * n,
            "dotted": "tracking." + ".".join(["a"] * n) + " = 1",
            "header": "[" + ".".join(["a"] * max(n, 1)) + "]\n",
            "array-of-tables": "[[" + ".".join(["a"] * max(n, 1)) + "]]\n",
        }[form]
    if kind == "default-mutated":
        lines = config.default_toml().splitlines()
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(lines) - 1))
            if "=" in lines[i] and not lines[i].startswith("#"):
                key = lines[i].split("=")[0].strip()
                lines[i] = f"{key} = {toml_value(draw(values))}"
        return "\n".join(lines)
    out = []
    for _ in range(draw(st.integers(0, 4))):
        name = draw(st.sampled_from(SECTION_NAMES) | st.text(min_size=1, max_size=6))
        out.append(f"[{json.dumps(name)}]")
        for _ in range(draw(st.integers(0, 4))):
            key = draw(st.sampled_from(KEYS.get(name) or ["x"]) | st.text(min_size=1, max_size=6))
            out.append(f"{json.dumps(key)} = {toml_value(draw(values))}")
    return "\n".join(out)


def load_config(path: Path) -> str:
    try:
        cfg = config.load(path)
    except ConfigError as e:
        assert str(path) in str(e) or "--config" in str(e)
        assert len(str(e)) < 2000  # a megabyte value is not a megabyte message
        return "ConfigError"
    assert all(isinstance(getattr(cfg, sec.NAME), sec) for sec in config.SECTIONS)
    return "valid config"


@given(documents())
@example("[triggers]\nevdev_key = []")  # found by the fuzz profile: an AttributeError
def test_fuzz_config_toml_is_a_config_or_a_config_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("cfg", numbered=True) / "config.toml"
    path.write_text(text, errors="surrogatepass")
    budget.run("config TOML", lambda: load_config(path))


@given(st.binary(max_size=2000))
def test_fuzz_config_bytes(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("cfgb", numbered=True) / "config.toml"
    path.write_bytes(data)
    budget.run("config TOML (random bytes)", lambda: load_config(path))


@pytest.mark.parametrize(
    "text, why",
    [
        ("a = " + "[" * 100_000 + "]" * 100_000, "nested at most 32"),
        ("a = " + "{b = " * 3000 + "1" + "}" * 3000, "nested at most 32"),
        (".".join(["a"] * 50_000) + " = 1", "nested at most 32"),  # minutes in tomllib
        ("x = 1\n" * 200_000, "at most 1048576 bytes"),
        ("a = " + "9" * 5000, "valid TOML"),  # an int past Python's digit limit
    ],
)
def test_nesting_and_size_over_the_limit_is_a_config_error_in_check(tmp_path, text, why):
    path = tmp_path / "hostile.toml"
    path.write_text(text)
    r = subprocess.run(
        [sys.executable, "-m", "device", "config", "--check", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 78, r.stderr
    assert "Traceback" not in r.stderr and str(path) in r.stderr and why in r.stderr


def test_the_default_config_and_legit_nesting_pass_the_scan():
    assert toml_depth(config.default_toml()) <= 2
    legit = '[[serial.channels]]\nsource = "a.b.c[[[{{"  # [[[[ {{{{ a.b.c.d.e\nx = [[1.5], [2]]\n'
    assert toml_depth(legit) <= 3


def test_sighup_with_a_deep_config_keeps_the_running_one(calib_test_video, tmp_path):
    from test_service_faults import Running, make_service

    from device.tracking.video_camera import VideoCamera

    conf = tmp_path / "c.toml"
    conf.write_text('[service]\ncalibrate_at_start = "never"\n')
    service = make_service(
        conf.read_text(),
        lambda: VideoCamera(calib_test_video, loop=True),
        load_config=lambda: config.load(conf),
    )
    run = Running(service)
    try:
        run.ready()
        conf.write_text("[tracking]\nx = " + "[" * 50_000 + "]" * 50_000)
        assert service.reload() is False
        assert "nested at most 32" in service.snapshot().config.error
        assert service.state == "running" and service.loop.error is None
    finally:
        assert run.stop() == "test"


# ---------------------------------------------------------------- calibration JSON

SEED = make_profile("seed")
DEFAULT = make_profile("default")
PROFILES = {"seed": SEED, "default": DEFAULT}


def valid_doc(profile: str) -> dict:
    p = PROFILES[profile]
    shapes = {
        n: {"min": -1.0, "max": 1.0, **({"neutral": 0.0} if p.needs_neutral else {})}
        for n in p.shapes
    }
    return {
        "kind": "facear-calibration",
        "schema": 1,
        "profile": profile,
        "landmarks": "dlib",
        "mirror": False,
        "created": "",
        "samples": 10,
        "shapes": shapes,
        "rotation_reference": {"pitch": 0.0, "yaw": 0.0, "roll": 0.0},
    }


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def calibration_texts(draw) -> tuple[str, str]:
    """(text, profile it is loaded for): valid files mutated, random JSON, deep nesting."""
    profile = draw(st.sampled_from(["seed", "default"]))
    kind = draw(st.sampled_from(["mutated", "mutated", "json", "deep", "text"]))
    if kind == "json":
        return json.dumps(draw(json_values)), profile
    if kind == "text":
        return draw(st.text(max_size=300)), profile
    if kind == "deep":
        n = draw(st.integers(0, 100_000))
        return '{"shapes": ' + "[" * n + "]" * n + "}", profile
    doc = valid_doc(draw(st.sampled_from(["seed", "default"])))
    targets = [doc, doc["shapes"], doc["rotation_reference"], *doc["shapes"].values()]
    for _ in range(draw(st.integers(1, 3))):
        target = draw(st.sampled_from(targets))
        # a key it has, or any other (one an earlier step emptied has none left to pick)
        names = st.text(max_size=6)
        key = draw(st.sampled_from(sorted(target)) | names if target else names)
        if draw(st.booleans()):
            target.pop(key, None)
        else:
            target[key] = draw(json_values)
    return json.dumps(doc), profile


def load_calibration(path: Path, profile: str) -> str:
    try:
        cal = calib.load_calibration(path, requirements(profile, "dlib"))
    except CalibrationFileError as e:
        assert str(e).startswith(f"{path}: ")
        return "CalibrationFileError"
    assert isinstance(cal, Calibration)
    # what passes the check is usable by its profile: no KeyError on the first frame
    p = PROFILES[profile]
    m = Measurement(np.zeros((68, 2)), np.zeros(len(p.shapes)), np.zeros(3), True)
    p.solve(m, cal)
    return "valid Calibration"


@given(calibration_texts())
def test_fuzz_calibration_json_is_a_calibration_or_its_error(tmp_path_factory, case):
    text, profile = case
    path = tmp_path_factory.mktemp("cal", numbered=True) / "calibration.json"
    path.write_text(text, errors="surrogatepass")
    budget.run("calibration JSON", lambda: load_calibration(path, profile))


@given(st.binary(max_size=2000))
def test_fuzz_calibration_bytes(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("calb", numbered=True) / "calibration.json"
    path.write_bytes(data)
    budget.run("calibration JSON (random bytes)", lambda: load_calibration(path, "default"))


def test_calibration_over_the_size_and_depth_limits(tmp_path):
    deep, big = tmp_path / "deep.json", tmp_path / "big.json"
    deep.write_text("[" * 200_000 + "]" * 200_000)
    big.write_bytes(b" " * (calib.MAX_BYTES + 1))
    with pytest.raises(CalibrationFileError, match="nested deeper than 32"):
        Calibration.load(deep)
    with pytest.raises(CalibrationFileError, match="larger than 1048576 bytes"):
        Calibration.load(big)
    with pytest.raises(CalibrationFileError, match="corrupt or truncated"):  # 5000 digits
        Calibration.load(_write(tmp_path / "digits.json", '{"samples": ' + "9" * 5000 + "}"))
    with pytest.raises(CalibrationFileError, match="malformed field"):  # int(Infinity)
        doc = {**valid_doc("seed"), "samples": "__inf__"}
        Calibration.load(
            _write(tmp_path / "inf.json", json.dumps(doc).replace('"__inf__"', "Infinity"))
        )


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path
