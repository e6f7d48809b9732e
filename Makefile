# The two set-up commands of the README. Each creates or reuses .venv, installs what it needs
# (Debian packages through apt-get when missing; we run as root here), and then runs.
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
APT_RUN := libllvm19
APT_TEST:= libllvm19 prosody chromium iproute2

.PHONY: demo test test-fast bench system-run system-test clean

# The main job: the built-in heterogeneous scene rendered through two render-agent processes
# over the embedded XMPP server; image, report and ACL trace under runs/demo/.
demo: system-run $(STAMP)
	$(VENV)/bin/magarro render hetero -o runs/demo/hetero.png --agents 2 --width 160 --height 120 \
	  --spp 64 --max-depth 8 --tasks 16 --level 3 --opt N

test: system-test $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q

# The pure and in-process tests only (seconds), without the slow end-to-end ones.
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

# The benchmarks of docs/benchmarks.md (minutes; a 4096-spp reference the first time).
bench: system-run $(STAMP)
	$(PY) -m pip install -q -e ".[test,bench]"
	$(PY) bench/paper_tables.py

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

system-run:
	@sh -c 'missing=""; for p in $(APT_RUN); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	  [ -z "$$missing" ] || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; }'

system-test:
	@sh -c 'missing=""; for p in $(APT_TEST); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	  [ -z "$$missing" ] || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; }'

clean:
	rm -rf $(VENV) runs .pytest_cache
