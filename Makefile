# Quick start: `make demo` (the main job on the default data) and `make test`.
# Each target creates the virtual environment it needs; nothing is installed outside it.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PREPARED ?= prepared/cmu60
# Each demo trains into a new run folder: nothing of an earlier demo (or of yours) is deleted.
DEMO_STAMP := $(shell date +%Y%m%d-%H%M%S)
RUN ?= runs/demo-st_attention-$(DEMO_STAMP)
# The demo's training budget in minutes (2 CPU cores: about 2 epochs of the paper's model).
MINUTES ?= 8

.PHONY: demo test venv clean

venv: $(VENV)/.installed

# torch is pinned to 2.13.0, which installs here from a local CPU build. fairmotion 0.0.4 is the
# reference implementation the tests compare against; it pins a torch that no longer installs, so it
# goes in with --no-deps (numpy and scipy are all its metric and BVH reader need).
$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test,tensorboard]'
	$(PY) -m pip install -q --no-deps fairmotion==0.0.4
	touch $@

# The main job: get the CMU benchmark, prepare it (cmu60 protocol), train the paper's spatio-temporal
# attention model with the outlier loss (and the residual repair, without which it does not beat
# zero-velocity at this budget; see README), and print the test table beside zero-velocity.
demo: venv
	@set -e; dir=$$($(PY) -m motionpred download cmu); \
	$(PY) -m motionpred prepare "$$dir" --out $(PREPARED); \
	$(PY) -m motionpred info $(PREPARED); \
	$(PY) -m motionpred train --data $(PREPARED) --model st_attention --set model.residual=true \
		--loss mse+outlier:vel=0.1,acc=0.1 --set data.train_stride=2 --max-minutes $(MINUTES) --epochs 100 \
		--out $(RUN); \
	$(PY) -m motionpred evaluate $(RUN) --data $(PREPARED) --split test --baseline --json $(RUN)/test.json

test: venv
	$(PY) -m pytest -q

# Only what the Makefile built; prepared/ and runs/ hold your data and results and are kept.
clean:
	rm -rf $(VENV) build *.egg-info
