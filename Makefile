# Every target sets up .venv itself, so a fresh clone needs only `make demo` or `make test`.
# `make demo` (and the other runs) install the package alone; `make test` adds what the tests
# need: the test and Ray extras and, as root, Debian's chromium for the browser test.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
RL_STAMP := $(VENV)/.installed-rl
OUT ?= out/pendulum

.PHONY: demo test docs bench bench-ray inspection suitcase sweep options notebooks install install-test install-rl clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	@# The browser test (tests/test_browser.py) needs Debian's chromium + chromedriver; nothing
	@# downloads a browser at run time. Installed here when missing and root, else a warning.
	@if ! { command -v chromium && command -v chromedriver; } >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	      chromium chromium-driver; \
	  else \
	    echo "warning: chromium/chromedriver missing; as root: apt-get install -y chromium" \
	      "chromium-driver (tests/test_browser.py fails without them)" >&2; \
	  fi; \
	fi
	@# The ray extra too: tests/test_ray.py runs a local Ray cluster (about a minute); the
	@# docs extra: the suite builds the documentation site; and the rl extra: the options tests.
	$(PY) -m pip install --quiet -c constraints.txt -e ".[test,ray,docs,rl]"
	touch $(TEST_STAMP)

$(RL_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -c constraints.txt -e ".[rl]"
	touch $(RL_STAMP)

install: $(STAMP)

install-rl: $(RL_STAMP)

install-test: $(TEST_STAMP)

demo: $(STAMP)
	$(VENV)/bin/sdn-drake pendulum --out $(OUT)

# Two test processes (pytest-xdist), each test module on one of them (tests/conftest.py).
test: $(TEST_STAMP)
	$(PY) -m pytest -q -n 2 --dist loadgroup

inspection: $(STAMP)
	$(VENV)/bin/sdn-drake inspection --out out/inspection

suitcase: $(STAMP)
	$(VENV)/bin/sdn-drake suitcase --out out/suitcase

sweep: $(STAMP)
	$(VENV)/bin/sdn-drake sweep inspection --out out/sweep

# The identified modes re-used as options (docs/options.md): each task's checkpoint comes from
# its pipeline's output (made first when missing).
options: $(RL_STAMP)
	test -f out/pendulum/sdn.npz || $(MAKE) demo
	test -f out/inspection/sdn.npz || $(MAKE) inspection
	$(VENV)/bin/sdn-drake options pendulum --checkpoint out/pendulum/sdn.npz --out out/options_pendulum
	$(VENV)/bin/sdn-drake options inspection --checkpoint out/inspection/sdn.npz \
	  --out out/options_inspection

bench: $(STAMP)
	$(PY) benchmarks/bench_pendulum.py

bench-ray: $(TEST_STAMP)
	$(PY) benchmarks/bench_ray.py

docs: $(TEST_STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

notebooks: $(TEST_STAMP)
	$(PY) examples/execute.py

clean:
	rm -rf $(VENV) out site
