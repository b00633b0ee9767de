"""Rules of the suite itself: every skip goes through helpers.missing, which fails in CI."""

import re
from pathlib import Path

import pytest
from helpers import in_ci, missing

TESTS = Path(__file__).resolve().parent
# the ways pytest skips or expects a failure
SKIPS = re.compile(
    r"pytest\s*\.\s*(skip|xfail|importorskip)\b|\bmark\s*\.\s*(skip|skipif|xfail)\b"
    r"|\bunittest\s*\.\s*skip|\bSkipTest\b|\bskipif\b"
)


def skip_uses(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if SKIPS.search(line)]


def test_the_pattern_finds_each_way_to_skip():
    for line in (
        "pytest.skip('x')",
        "pytest.importorskip('gpiod')",
        "@pytest.mark.skipif(a)",
        "@pytest.mark.skip",
        "pytest.xfail('x')",
        "raise unittest.SkipTest('x')",
        "skip = pytest.mark.skipif",
    ):
        assert skip_uses(line), line
    assert not skip_uses("assert d.stats.skipped_bytes == 0  # fmt: skip")


def test_every_skip_goes_through_the_helper():
    # helpers.py holds the one allowed use; this file, the pattern's examples
    own = {"helpers.py", Path(__file__).name}
    found = {}
    for path in sorted(TESTS.rglob("*.py")):
        if path.name not in own and (uses := skip_uses(path.read_text())):
            found[str(path.relative_to(TESTS))] = uses
    assert not found, f"skip through helpers.missing/require/need_* instead: {found}"


def test_missing_fails_in_ci_and_skips_elsewhere(monkeypatch):
    monkeypatch.setenv("CI", "true")
    assert in_ci()
    with pytest.raises(pytest.fail.Exception, match="apt-get install qemu-system-x86"):
        missing("qemu-system-x86_64 not installed (apt-get install qemu-system-x86)")
    for value in ("", "false", "0"):
        monkeypatch.setenv("CI", value)
        assert not in_ci()
        with pytest.raises(pytest.skip.Exception, match="apt-get install qemu-system-x86"):
            missing("qemu-system-x86_64 not installed (apt-get install qemu-system-x86)")
