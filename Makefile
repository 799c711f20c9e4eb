# Two entry points, both self-contained on a fresh clone (see README):
#   make bench   install into .venv, then run the quick benchmark (the main job)
#   make test    install into .venv, then run the test suite and build the docs site (--strict)
# and the long one behind the published tables (docs/results.md):
#   make full    the full suite, hypotheses and generalization study (hours; resumable)
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= runs/quick

.PHONY: install bench test docs full mutate
install: $(VENV)/.installed

# torch 2.13.0 first: it is a CPU build on this machine's disk; the pyproject range accepts it.
$(VENV)/.installed: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[test,ray,docs]"
	touch $@

bench: install
	$(BIN)/dacph compare --quick --task pendulum --out $(OUT)

# one pytest-xdist worker per core (at most 4), a test file to a worker (tests/conftest.py)
test: install
	$(BIN)/python -m pytest -n auto --maxprocesses 4 --dist loadfile
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet --site-dir site

# the documentation site alone (docs/, mkdocs.yml) into site/; a broken link or a missing page fails
docs: install
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# The full protocols (docs/paper.md), in order: the leaderboard on fresh seeds 15-19 at every task's budget, the
# paper's claims (H1, reading the suite's identical runs, and findings 1, 2 and 6), then
# every task's suite runs over the generalization grid, and the retuning claim under the port
# reward (the hypotheses' port runs, and DAC on the port reward on pendulum-hard, over the same
# grid; they need HYP's reward and integrator). About 23 h on 2 cores; each step reuses
# and resumes what an earlier call left, so `make full` again continues where it stopped (each
# command's first line says what is left and, where runs of the same task and method have
# finished, how long it should take). FULL: the parent folder; FLAGS: added to every command
# (FLAGS=--reuse-stale takes runs that older code made); HYP: the hypotheses experiments (the
# H2-H4 ones, observer excitation adaptive schedule shield, add 40 pendulum runs, about 3 h;
# designs, H5, adds 20 runs on pendulum-hard and arm2-hard).
FULL ?= runs
FLAGS ?=
HYP ?= h1 reward integrator gamma
full: install
	$(BIN)/dacph suite --first-seed 15 --seeds 5 --out $(FULL)/suite-full $(FLAGS)
	$(BIN)/dacph leaderboard --from-suite $(FULL)/suite-full --references --write
	$(BIN)/dacph hypotheses --first-seed 15 --experiments $(HYP) --runs-from $(FULL)/suite-full \
		--out $(FULL)/hyp-full $(FLAGS)
	$(BIN)/dacph generalize --runs $(FULL)/suite-full --out $(FULL)/gen-full $(FLAGS)
	$(BIN)/dacph generalize --runs $(FULL)/hyp-full --only 'pendulum__dac__reward-port__*' \
		--no-randomized --out $(FULL)/gen-port $(FLAGS)
	$(BIN)/dacph generalize --runs $(FULL)/hyp-full --no-randomized --out $(FULL)/gen-port-int \
		--only 'pendulum__dac__reward-port_integrator-true__*' $(FLAGS)
	$(BIN)/dacph compare --task pendulum-hard --methods dac --env reward=port --seeds 5 \
		--first-seed 15 --out $(FULL)/port-hard $(FLAGS)
	$(BIN)/dacph generalize --runs $(FULL)/port-hard --no-randomized --out $(FULL)/gen-port-hard $(FLAGS)

# Mutation testing of the core (docs/mutation.md): one mutmut pass per group of modules, each
# running only its own tests; writes runs/mutate/report.md. Not part of `make test` (hours on
# 2 cores; a second call re-runs only what changed). GROUPS: some of stats fast components
# dacph tasks evaluate; SAMPLE=K: K mutants of each module, a seeded draw.
GROUPS ?= stats fast components dacph tasks evaluate score
SAMPLE ?=
mutate: install
	$(BIN)/python -c "import mutmut" 2>/dev/null || $(BIN)/pip install -q -e ".[test,mutate]"
	nice -n 10 $(BIN)/python tools/mutate.py --groups $(GROUPS) $(if $(SAMPLE),--sample $(SAMPLE))
