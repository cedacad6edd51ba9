# Two commands do everything on a fresh machine: `make run` (main job) and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
NETNS := ../shared/tools/netns-run
STAMP := $(VENV)/.tribodyn-installed

.PHONY: setup run test test-slow bench clean
setup: $(STAMP) msgs

$(VENV)/bin/python:
	python3 -m venv $(VENV)

# Reinstall when the dependency list changes.
$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install -q -e '.[test,report,cluster]'
	$(PY) -m pip install -q -r msgs_schema/build-requirements.txt
	touch $@

# The interface package is rebuilt only when its files change (hash stamp inside the script).
msgs: $(STAMP)
	bash msgs_schema/build.sh $(VENV)

run: setup
	$(NETNS) env ROS_LOG_DIR=$(CURDIR)/build/ros_log $(VENV)/bin/tribodyn up

# pytest exit 5 (no tests collected) fails like any other error. The default suite leaves out the
# tests marked slow (minutes each; pytest's summary counts them as deselected); `make test-slow`
# runs them, and .ci/run runs both.
PYTEST := $(NETNS) env ROS_LOG_DIR=$(CURDIR)/build/ros_log $(PY) -m pytest -q

test: setup
	$(PYTEST) -m "not slow" tests; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test: no tests were collected: failing" >&2; fi; \
	  echo "make test: the tests marked slow were left out (deselected above); make test-slow runs them"; exit $$rc

test-slow: setup
	$(PYTEST) -m slow tests; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test-slow: no tests were collected: failing" >&2; fi; exit $$rc

bench: setup
	$(NETNS) $(PY) -m bench

clean:
	rm -rf build $(VENV)
