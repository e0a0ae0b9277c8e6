# Every target sets up .venv itself, so a fresh clone needs only `make demo` or `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out/pendulum

.PHONY: demo test bench inspection suitcase sweep notebooks install clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e ".[test]"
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

notebooks: $(STAMP)
	$(PY) examples/execute.py

clean:
	rm -rf $(VENV) out
