# The two commands the README opens with: `make demo` (run-time packages only) and
# `make test` (adds the test toolchain).
.PHONY: setup setup-test demo test test-arm64 lint bench

setup:
	bash scripts/setup.sh

setup-test:
	bash scripts/setup.sh --test

demo: setup
	.venv/bin/facear demo

test: setup-test
	.venv/bin/python -m pytest -q

# a Debian 12 arm64 root under qemu-user: the README's set-up, `facear track`, `facear render`
# (tens of minutes, root; not part of `make test`: docs/arm64.md)
test-arm64:
	nice -n 15 bash scripts/test-arm64.sh

lint: setup-test
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/mypy device/arkit.py device/seed.py device/filters.py device/calibration.py device/expressions.py device/face3d.py device/appearance.py device/priority.py device/web/overlay.py device/web/qr.py hw_sim/evaluate.py
