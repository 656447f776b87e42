# dpflex: `make run` and `make test` are all a new machine needs (Python 3.11).
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install lock run live-demo test lint types unit bench clean browser node mutation

# The product, its dev tools and the benchmark's extra, at the versions constraints.txt pins.
$(STAMP): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "needs $(PYTHON) on PATH"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e '.[dev,bench]'
	touch $(STAMP)

# The JavaScript lint (eslint, at the versions package-lock.json pins) for `make lint`:
# Node.js 20 or newer and npm. `make install` installs it where npm is on PATH (the
# product itself needs no Node: `make run` works without it); `make lint` (so `make test`)
# requires it, and installs Debian's nodejs and npm first when npm is missing (`node`).
NODE_STAMP := node_modules/.installed
$(NODE_STAMP): package.json package-lock.json | node
	@command -v npm >/dev/null 2>&1 || { echo "needs Node.js 20+ and npm on PATH (the JavaScript lint)"; exit 2; }
	npm ci --no-audit --no-fund --loglevel=error
	touch $(NODE_STAMP)

install: $(STAMP)
	@if command -v npm >/dev/null 2>&1; then $(MAKE) --no-print-directory $(NODE_STAMP); \
	else echo "make: no npm on PATH: the JavaScript lint (make lint) needs Node.js 20+ and npm"; fi

# Pin constraints.txt to the versions installed in .venv (the whole dependency tree of
# dpflex[dev,bench]). After changing a requirement in pyproject.toml, or to move to newer
# versions (`$(BIN)/pip install --upgrade --upgrade-strategy eager -e '.[dev,bench]'`),
# run `make lock`, then `make test`, and commit both files.
lock: install
	$(BIN)/python tools/lock.py dev bench > constraints.txt

# The product: migrate the SQLite database under ./data, load the demo fleet and profile,
# serve the API (and the dashboard) with an embedded worker on http://$(HOST):$(PORT)
# (`make run PORT=8001` for another port; DPFLEX_HOST / DPFLEX_PORT are the defaults).
HOST ?= $(or $(DPFLEX_HOST),127.0.0.1)
PORT ?= $(or $(DPFLEX_PORT),8000)
run: install
	$(BIN)/dpflex migrate
	$(BIN)/dpflex load-demo
	@echo "dpflex: serving on http://$(HOST):$(PORT) (API docs at /docs); Ctrl-C stops it"
	$(BIN)/dpflex serve --host $(HOST) --port $(PORT)

# In a second terminal while `make run` serves: a live session (docs/live.md) on the demo
# fleet in dispatch mode, a day at 60 times the wall clock, driven by `dpflex plant` (the
# simulated buildings and PV meter); the dashboard shows it at /live/{id}. Ctrl-C stops the
# plant (tools/live_demo.py; SPEED=600 for a day in 2.4 minutes).
SPEED ?= 60
live-demo: install
	$(BIN)/python tools/live_demo.py --url http://$(HOST):$(PORT) --speed $(SPEED)

# ruff, the layers' import contracts of pyproject.toml ([tool.importlinter]) and eslint
# on the dashboard's JavaScript (eslint.config.js)
lint: install $(NODE_STAMP)
	$(BIN)/ruff check backend tests tools $(wildcard bench)
	$(BIN)/lint-imports
	npx --no-install eslint frontend

types: install
	$(BIN)/mypy

# The browser tests (tests/e2e) drive Debian's Chromium (`playwright install` cannot
# download here): install it when missing, as root or with sudo; otherwise they skip.
browser:
	@if command -v chromium >/dev/null 2>&1 || [ -x /usr/bin/chromium ]; then :; \
	elif [ "$$(id -u)" = 0 ]; then \
		echo "make: installing Debian's chromium for the browser tests"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then \
		echo "make: installing Debian's chromium for the browser tests (sudo)"; \
		sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	else \
		echo "make: no chromium, and neither root nor sudo to install it: the browser tests (tests/e2e) will be skipped (and fail where CI or DPFLEX_REQUIRE_BROWSER is set)"; \
	fi

# Node.js and npm for the JavaScript lint (`make lint`, so `make test`): when npm is missing,
# install Debian's nodejs and npm, as root or with sudo (as `browser` does chromium);
# otherwise the lint stops saying what it needs. Debian 12's Node.js 18 runs this eslint
# (npm warns that package.json asks for 20). Nothing happens where npm is on PATH.
node:
	@if command -v npm >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ]; then \
		echo "make: installing Debian's nodejs and npm for the JavaScript lint"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm >/dev/null; \
	elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then \
		echo "make: installing Debian's nodejs and npm for the JavaScript lint (sudo)"; \
		sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm >/dev/null; \
	else \
		echo "make: no npm, and neither root nor sudo to install it: the JavaScript lint (make lint, make test) needs Node.js 20+ and npm"; \
	fi

# Two xdist workers; --dist loadgroup: the tests marked xdist_group("live") (tests/plant,
# the live end-to-end modules, which start their scenarios side by side) go to one worker
# together, and first (xdist queues the largest group first), while the other runs the rest.
unit: install browser
	$(BIN)/pytest -n 2 --dist loadgroup -q

test: lint types unit

bench: install
	$(BIN)/dpflex bench

# Mutation testing (mutmut) of the modules that carry the product's claims, one module at a
# time against its own fast test selection (bench/mutation.py); NOT part of `make test`.
# `make mutation MODULES="privacy mpc"` runs some; results in bench/results/mutation.json.
MODULES ?=
mutation: install
	@$(BIN)/python -c "import mutmut" 2>/dev/null || $(BIN)/pip install --quiet -c constraints.txt -e '.[dev,bench,mutation]'
	nice -n 10 $(BIN)/python -m bench.mutation $(MODULES)

clean:
	rm -rf $(VENV) runs .mutation node_modules
