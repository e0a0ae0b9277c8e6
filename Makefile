# Every target sets up .venv itself, so a fresh clone needs only `make demo` or `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out/pendulum

.PHONY: demo test bench bench-ray inspection suitcase sweep notebooks install clean

$(STAMP): pyproject.toml constraints.txt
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
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	@# The ray extra too: tests/test_ray.py runs a local Ray cluster (about a minute).
	$(PY) -m pip install --quiet -c constraints.txt -e ".[test,ray]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/sdn-drake pendulum --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest -q

inspection: $(STAMP)
	$(VENV)/bin/sdn-drake inspection --out out/inspection

suitcase: $(STAMP)
	$(VENV)/bin/sdn-drake suitcase --out out/suitcase

sweep: $(STAMP)
	$(VENV)/bin/sdn-drake sweep inspection --out out/sweep

bench: $(STAMP)
	$(PY) benchmarks/bench_pendulum.py

bench-ray: $(STAMP)
	$(PY) benchmarks/bench_ray.py

notebooks: $(STAMP)
	$(PY) examples/execute.py

clean:
	rm -rf $(VENV) out
