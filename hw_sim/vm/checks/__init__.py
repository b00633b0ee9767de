"""Guest checks, one module per topic; see hw_sim/vm/registry.py and docs/vm-harness.md."""
