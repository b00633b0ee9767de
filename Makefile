# The two commands the README opens with: `make demo` (run-time packages only) and
# `make test` (adds the test toolchain).
.PHONY: setup setup-test demo test check test-arm64 lint bench mutate fuzz synth-people

setup:
	bash scripts/setup.sh

setup-test:
	bash scripts/setup.sh --test

demo: setup
	.venv/bin/facear demo

test: setup-test
	.venv/bin/python -m pytest -q

# units and fast integration: everything but the tests marked slow (a generated synthetic
# video, a real clip, a browser) and the VM boots (pyproject.toml's markers)
check: setup-test
	.venv/bin/python -m pytest -q -m "not slow and not vm"

# the property-based fuzz tests with many more examples (tests/conftest.py's "fuzz" profile)
fuzz: setup-test
	HYPOTHESIS_PROFILE=fuzz .venv/bin/python -m pytest -q tests/test_fuzz_*.py

# a Debian 12 arm64 root under qemu-user: the README's set-up, `facear track`, `facear render`
# (tens of minutes, root; not part of `make test`: docs/arm64.md)
test-arm64:
	nice -n 15 bash scripts/test-arm64.sh

lint: setup-test
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/mypy device hw_sim headless_render

# a handful of plausible bugs, one at a time in a copy of the tree: each must fail a test
mutate: setup-test
	.venv/bin/python scripts/mutate.py

# Every person of ../shared/devdata/faces (or $FACEAR_FACES) in the scenarios `facear accuracy
# --people` reads, into $XDG_CACHE_HOME/facear (3-4 min and 100-160 MB a person: about 15 GB).
synth-people: setup
	.venv/bin/python -c "from hw_sim import synth; synth.cache_people('all')"
