# The two commands of the README: `make demo` (set up, run the main job) and `make test`.
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-all lint perf compile-verdicts reports

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

demo: setup
	$(VENV)/bin/bench run --method ours --labels 1

# The tests spread over the cores (pytest-xdist), the ten slowest listed and the whole run
# held to its time budget (tests/time_budget.py). `test` leaves out the end-to-end tests
# marked slow (the developer loop); `test-all` runs every test: what CI runs (.ci/run).
PYTEST := $(VENV)/bin/python -m pytest -n auto --maxprocesses 4 -p tests.time_budget --durations=10

test: setup
	$(PYTEST) -m "not slow"

test-all: setup
	$(PYTEST) --time-budget 1800

# Every report with run records remade from its records alone, then the index.
reports: setup
	$(VENV)/bin/python -c "from pathlib import Path; from bench.cli import main; \
	from bench.report.index import report_commands; \
	[main(c) for c in report_commands(Path('reports'))]; main(['index'])"

lint: setup
	$(VENV)/bin/ruff check .

perf: setup
	$(VENV)/bin/python -m pytest benchmarks --benchmark-enable --benchmark-only \
		--benchmark-json=reports/benchmarks.json

# What --compile auto reads: an eager and a compiled step of each torch method, timed on
# this machine (a few minutes: compiling is the slow part).
compile-verdicts: setup
	VIEWBENCH_NO_BENCH_REPORT=1 $(VENV)/bin/python -m pytest benchmarks/test_throughput.py \
		-k "train_step and not bf16 and not jax" --benchmark-enable --benchmark-only
