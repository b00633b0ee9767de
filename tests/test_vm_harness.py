"""The VM harness's host-side parts without booting: the check registry, the plan and the
guest runner (which is plain Python and runs on the host as well)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hw_sim.vm import KERNEL_MODULES, discover, guest_check
from hw_sim.vm.registry import CHECKS

REPO = Path(__file__).resolve().parents[1]


def test_checks_are_discovered_with_their_modules():
    checks = discover()
    assert list(checks)[0] == "harness_basics"
    v4l2 = [c for c in checks.values() if c.name.startswith("v4l2_")]
    assert {"v4l2_formats", "v4l2_stream", "v4l2_disconnect", "v4l2_track"} <= {
        c.name for c in v4l2
    }
    assert all(
        c.modules == ("vivid",) and c.target.startswith("hw_sim.vm.checks.v4l2:") for c in v4l2
    )


def test_vivid_gives_a_capture_and_an_output_node():
    params = dict(p.split("=") for p in KERNEL_MODULES["vivid"].split())
    node_types = int(params["node_types"], 0)
    assert node_types & 0x1 and node_types & 0x100  # video capture, video output
    assert (params["vid_cap_nr"], params["vid_out_nr"]) == ("0", "1")


def test_registry_refuses_unknown_modules_and_duplicate_names():
    with pytest.raises(ValueError, match="unknown kernel modules"):
        guest_check("x", modules=("gpio-sim",))(lambda ctx: {})
    guest_check("dup_probe")(lambda ctx: {})
    try:
        with pytest.raises(ValueError, match="registered twice"):

            def other(ctx):
                return {}

            guest_check("dup_probe")(other)
    finally:
        CHECKS.pop("dup_probe", None)


def plan(tmp_path: Path, checks: list[dict]) -> Path:
    path = tmp_path / "plan.json"
    path.write_text(
        json.dumps(
            {
                "repo": str(REPO),
                "python": sys.executable,
                "results": str(tmp_path),
                "modules": KERNEL_MODULES,
                "checks": checks,
            }
        )
    )
    return path


def test_guest_runner_writes_a_result_per_check(tmp_path):
    p = plan(
        tmp_path,
        [
            {
                "name": "harness_basics",
                "target": "hw_sim.vm.checks.harness:basics",
                "modules": [],
                "timeout_s": 60,
            },
            {"name": "broken", "target": "json:dumps", "modules": [], "timeout_s": 60},
            {"name": "slow", "target": "slow_check:run", "modules": [], "timeout_s": 0.5},
        ],
    )
    (tmp_path / "slow_check.py").write_text("import time\ndef run(ctx):\n    time.sleep(30)\n")
    env = {**os.environ, "PYTHONPATH": f"{REPO}:{tmp_path}"}
    r = subprocess.run(
        [sys.executable, "-m", "hw_sim.vm.guest", str(p)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1  # two of three failed
    good = json.loads((tmp_path / "harness_basics.json").read_text())
    assert good["ok"] and good["value"]["results_file"] == str(tmp_path / "written-by-guest.txt")
    broken = json.loads((tmp_path / "broken.json").read_text())
    assert not broken["ok"] and "TypeError" in broken["error"]
    assert "TypeError" in (tmp_path / "broken.log").read_text()
    slow = json.loads((tmp_path / "slow.json").read_text())
    assert not slow["ok"] and "timed out after 0.5 s" in slow["error"]
