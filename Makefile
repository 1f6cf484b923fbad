# Two commands for a newcomer: `make demo` and `make test`. Each sets everything up first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export OMP_NUM_THREADS := 1
export MKL_NUM_THREADS := 1
export MPLBACKEND := Agg

.PHONY: install test demo bench lint clean results test-ray test-benchmarl

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# torch 2.13.0 (CPU build) first: any other release pulls a multi-GB CUDA download.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[train,dev]"
	# numba compiles the engine's and the controller's kernels once, here (about 15 s), so
	# that a first run starts at once (flexmas_env/analysis/warmup.py).
	$(PY) -m flexmas_env.analysis.warmup
	touch $(STAMP)

test: lint
	$(PY) -m pytest -q

# The paper scenario without control (Case 1) and with the paper's controller (Case 2),
# Table 1, figures and tables into results/paper/, the markdown summary on the terminal.
demo: $(STAMP)
	$(VENV)/bin/flexmas-eval --policy zero --policy paper-etc --horizon 20 --seed 0 \
		--table1 --jobs 2 --format markdown --out results/paper

# The learned-policy table: flexmas-eval on the held-out seeds for every reference policy and
# every trained model committed under results/learning/ (evaluates only, no training).
results: $(STAMP)
	$(PY) -m training.results

# Speed tables on the terminal, results/bench.json and results/bench_growth.png (about 3-5 min;
# one thread). BENCH_ARGS=--quick for a short check of the script.
bench: $(STAMP)
	OMP_NUM_THREADS=1 $(PY) benchmarks/bench.py $(BENCH_ARGS)

# ruff on every Python folder; mypy on the package (its settings: pyproject.toml [tool.mypy]).
lint: $(STAMP)
	$(PY) -m ruff check flexmas_env baselines training benchmarks tests tools
	$(PY) -m mypy

# Ray (RLlib, Tune) pins its own gymnasium: its own virtualenv, tests/ray on a local Ray with
# 2 CPUs. torch 2.13.0 (CPU build) first, as above; the [ray] extra then keeps it.
RAY_VENV ?= .venv-ray
RAY_PY := $(RAY_VENV)/bin/python
RAY_STAMP := $(RAY_VENV)/.installed

$(RAY_STAMP): pyproject.toml
	$(PYTHON) -m venv $(RAY_VENV)
	$(RAY_PY) -m pip install -q torch==2.13.0
	$(RAY_PY) -m pip install -q -e ".[ray,dev]"
	touch $(RAY_STAMP)

test-ray: $(RAY_STAMP)
	RAY_DISABLE_USAGE_STATS=1 $(RAY_PY) -m pytest -q -p no:cacheprovider tests/ray

# BenchMARL 1.5.2 pins torchrl < 0.12 (the main venv has 0.14): its own virtualenv, where
# tests/benchmarl (the tasks, MAPPO and IPPO runs with an evaluation and a checkpoint) and the
# TorchRL env's tests (on torchrl 0.11) run. torch 2.13.0 (CPU build) first, as above.
BENCHMARL_VENV ?= .venv-benchmarl
BENCHMARL_PY := $(BENCHMARL_VENV)/bin/python
BENCHMARL_STAMP := $(BENCHMARL_VENV)/.installed

$(BENCHMARL_STAMP): pyproject.toml
	$(PYTHON) -m venv $(BENCHMARL_VENV)
	$(BENCHMARL_PY) -m pip install -q torch==2.13.0
	$(BENCHMARL_PY) -m pip install -q -e ".[benchmarl]" "pytest>=7" "hypothesis>=6"
	touch $(BENCHMARL_STAMP)

test-benchmarl: $(BENCHMARL_STAMP)
	$(BENCHMARL_PY) -m pytest -q -p no:cacheprovider tests/benchmarl tests/envs/test_torchrl_env.py

clean:
	rm -rf $(VENV) .venv-ray .venv-benchmarl .pytest_cache build *.egg-info
