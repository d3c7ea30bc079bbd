# Quick start: `make demo` (the main job on the default data) and `make test`.
# Each target creates the virtual environment it needs; nothing is installed outside it.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PREPARED ?= prepared/cmu-li
# Each demo trains into a new run folder: nothing of an earlier demo (or of yours) is deleted.
DEMO_STAMP := $(shell date +%Y%m%d-%H%M%S)
RUN ?= runs/demo-gcn-xyz-$(DEMO_STAMP)
# The demo's training budget in minutes (the whole demo takes about 2 more here).
MINUTES ?= 8
# The recipe of the report's hours; at 8 minutes its validation error is also below configs/gcn-xyz.json's
# (docs/benchmarks.md, "The demo's recipe").
DEMO_CONFIG ?= configs/gcn-xyz-skip-stages-mirror-speed14-drop0-balance05.json
# GNU OpenMP's worker threads spin between torch's operations instead of sleeping: more training
# steps on a CPU (docs/benchmarks.md, "OpenMP's wait policy"); set only for the demo's own commands,
# since spinning threads hold their cores while a process waits. `make demo OMP_WAIT_POLICY=` leaves
# OpenMP's default (a short spin, then sleep).
OMP_WAIT_POLICY ?= ACTIVE
DEMO_ENV := $(if $(OMP_WAIT_POLICY),OMP_WAIT_POLICY=$(OMP_WAIT_POLICY))

.PHONY: demo test venv clean

venv: $(VENV)/.installed

# torch is pinned to 2.13.0, which installs here from a local CPU build. fairmotion 0.0.4 is the
# reference implementation the tests compare against; it pins a torch that no longer installs, so it
# goes in with --no-deps (numpy and scipy are all its metric and BVH reader need).
$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test,tensorboard,export,sweep]'
	$(PY) -m pip install -q --no-deps fairmotion==0.0.4
	touch $@

# The main job: get the CMU benchmark, prepare it as the field scores it (the cmu-li protocol: LTD's
# and PGBIG's windows, 50 -> 25 frames), train the hour's recipe (the PGBIG-style graph network on 3D
# joint positions, DEMO_CONFIG) for $(MINUTES) minutes, and print every table of the protocol, its
# predictions mirror-averaged as the recipe is scored, beside zero-velocity and PGBIG's rows.
demo: venv
	@set -e; dir=$$($(PY) -m motionpred download cmu); \
	$(PY) -m motionpred prepare "$$dir" --protocol cmu-li --out $(PREPARED) -q; \
	$(DEMO_ENV) $(PY) -m motionpred train --data $(PREPARED) --config $(DEMO_CONFIG) \
		--max-minutes $(MINUTES) --out $(RUN); \
	$(DEMO_ENV) $(PY) -m motionpred evaluate $(RUN) --data $(PREPARED) --protocol cmu-li \
		--mirror-average --json $(RUN)/test.json -q

test: venv
	$(PY) -m pytest -q

# Only what the Makefile built; prepared/ and runs/ hold your data and results and are kept.
clean:
	rm -rf $(VENV) build *.egg-info
