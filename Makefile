# gvfrl: two commands for a fresh machine.
#   make demo   - create .venv, install, run the main job on the embedded simulator (small sizes)
#   make test   - the same install, then the test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# d3rlpy (bench_bcq's baseline) pins gymnasium==1.0.0: it gets its own environment, over the
# project's packages (a .pth file), with its pure-Python dependencies installed without pins.
D3VENV := .venv-d3rlpy
D3PKGS := d3rlpy==2.8.1 gymnasium==1.0.0 gym==0.26.2 gym-notices==0.1.0 h5py==3.16.0 \
	structlog==26.1.0 colorama==0.4.6 dataclasses-json==0.6.7 marshmallow==4.4.0 \
	typing-inspect==0.9.0 mypy_extensions==1.2.0 scikit-learn==1.9.1 joblib==1.6.0 \
	threadpoolctl==3.8.0 click==8.5.1 narwhals==2.31.0

.PHONY: install demo test bench bench-d3rlpy clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) -m gvfrl.pipeline

test: $(STAMP)
	$(PY) -m pytest -q

$(D3VENV)/.installed: $(STAMP)
	test -x $(D3VENV)/bin/python || $(PYTHON) -m venv $(D3VENV)
	$(D3VENV)/bin/python -m pip install --no-deps $(D3PKGS)
	$(PY) -c "import sysconfig; print(sysconfig.get_paths()['purelib'])" > \
		"$$($(D3VENV)/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/zz_gvfrl.pth"
	touch $@

bench-d3rlpy: $(D3VENV)/.installed

bench: $(STAMP) bench-d3rlpy
	$(PY) -m pip install -e '.[test,bench]'
	for b in bench/bench_*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) $(D3VENV) build *.egg-info
