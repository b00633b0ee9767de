# The two commands the README opens with: `make demo` and `make test`.
.PHONY: setup demo test fuzz lint bench

setup:
	bash scripts/setup.sh

demo: setup
	.venv/bin/facear demo

test: setup
	.venv/bin/python -m pytest -q

# the fuzz tests with many more examples per parser (tests/conftest.py's "fuzz" profile)
fuzz: setup
	HYPOTHESIS_PROFILE=fuzz .venv/bin/python -m pytest -q tests/test_fuzz_*.py

lint: setup
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/mypy device/arkit.py device/seed.py device/filters.py device/calibration.py device/expressions.py device/face3d.py device/appearance.py device/priority.py device/web/overlay.py device/web/qr.py hw_sim/evaluate.py
