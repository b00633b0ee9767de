# The two commands the README opens with: `make demo` and `make test`.
.PHONY: setup demo test lint bench mutate fuzz synth-people

setup:
	bash scripts/setup.sh

demo: setup
	.venv/bin/facear demo

test: setup
	.venv/bin/python -m pytest -q

# the property-based fuzz tests with many more examples (tests/conftest.py's "fuzz" profile)
fuzz: setup
	HYPOTHESIS_PROFILE=fuzz .venv/bin/python -m pytest -q tests/test_fuzz_*.py

lint: setup
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/mypy device/arkit.py device/seed.py device/filters.py device/calibration.py device/expressions.py device/face3d.py device/appearance.py device/priority.py device/web/overlay.py device/web/qr.py device/mesh.py device/mesh68.py device/mesh_features.py device/meshfit.py hw_sim/evaluate.py

# a handful of plausible bugs, one at a time in a copy of the tree: each must fail a test
mutate: setup
	.venv/bin/python scripts/mutate.py

# Every person of ../shared/devdata/faces (or $FACEAR_FACES) in the scenarios `facear accuracy
# --people` reads, into $XDG_CACHE_HOME/facear (3-4 min and 100-160 MB a person: about 15 GB).
synth-people: setup
	.venv/bin/python -c "from hw_sim import synth; synth.cache_people('all')"
