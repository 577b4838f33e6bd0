# The two commands of the README. Both create the virtual environment (.venv) when it is missing
# or older than pyproject.toml, so they work on a fresh machine with nothing installed.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test browser postgres

demo: $(STAMP)
	$(VENV)/bin/doorpass demo

# Two pytest processes, each test file whole on one of them (so a module's cluster or server
# starts once), the files with slow tests handed out first (tests/conftest.py).
test: $(STAMP) browser postgres
	$(VENV)/bin/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder --durations=25

# Headless Chromium for the MLflow UI check (tests/test_train_mlflow_ui.py): Debian's package,
# installed when missing and this is root on a Debian-like machine; otherwise that one check says
# it is skipped.
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
		&& apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } \
		|| echo "chromium is not installed: the MLflow UI screenshot check will be skipped"

# PostgreSQL for the team tracking server checks (tests/test_deploy_mlflow_postgres.py): Debian's
# package, installed the same way; Debian keeps its programs in /usr/lib/postgresql/N/bin.
postgres:
	@{ command -v initdb >/dev/null 2>&1 || ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; } \
		|| { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
		&& apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null; } \
		|| echo "PostgreSQL is not installed: the team tracking server checks will be skipped"

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip setuptools wheel
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)
