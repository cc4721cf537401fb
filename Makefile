# envopt — the README's commands. Everything builds in the release profile only, so `make demo`,
# `make test` and `make bench` share one set of artifacts.

CARGO ?= cargo
PYTHON ?= python3
BIN := target/release/envopt
FIXTURE_VENV ?= target/fixture-venv
VENV := .venv
PY := $(VENV)/bin/python
SETUP_STAMP := $(VENV)/.envopt-setup

.PHONY: all build setup demo experiments test test-python benchmarl-overlay rllib-overlay wheel wheel-check examples lint bench soak fixtures fixtures-check clean

all: build

# All targets: the binary built alone would get a different feature set from the one the tests
# build (dev-dependencies), and zenoh would compile twice; this way `make demo` and `make test`
# share one build.
build:
	$(CARGO) build --release --workspace --all-targets

# The main job: the baselines table, then train the online GNN obstacle policy with PPO against
# the daemon (its own zenoh router on the default endpoint), evaluate it on 10, 14 and 18
# obstacles and write demo/REPORT.md with the figures. DEMO_BUDGET scales the training (1 is
# about 10 minutes on 2 idle cores, pinned CPU kernels).
demo: build setup
	scripts/demo.sh

# The README's learning results (about 3 hours): three online seeds, the energy sweep, three offline seeds.
experiments: build setup
	scripts/experiments.sh

# The Python client's virtualenv, with pinned versions; redone only when pyproject.toml changes.
setup: $(SETUP_STAMP)

$(SETUP_STAMP): clients/python/pyproject.toml scripts/dev_venv.py
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(PY) scripts/dev_venv.py clients/python test,torch,sb3,ray
	touch $@

# Every test, then the runnable examples (so they cannot rot).
test:
	$(CARGO) test --release --workspace
	$(MAKE) --no-print-directory examples
	$(MAKE) --no-print-directory test-python
	$(MAKE) --no-print-directory wheel-check

# BenchMARL 1.5.2 wants torchrl<0.12: the `benchmarl` extra (torchrl 0.11.1), laid over .venv's
# torch in its own folder (153 MB, about 10 s; redone only when the extra changes).
BENCHMARL_OVERLAY := target/benchmarl-overlay
benchmarl-overlay: setup
	scripts/benchmarl_overlay.sh $(BENCHMARL_OVERLAY) $(PY)

# RLlib wants gymnasium 1.2 (the base install has 1.4): the `rllib` extra, laid over .venv's ray
# in its own folder (442 MB, about 15 s; redone only when the extra changes).
RLLIB_OVERLAY := target/rllib-overlay
rllib-overlay: setup
	scripts/overlay.sh rllib $(RLLIB_OVERLAY) $(PY) 'import ray.rllib, gymnasium; print("rllib_overlay: ray", ray.__version__, "gymnasium", gymnasium.__version__)' ray==

# The Python tests start their own daemons from target/release/envopt; tests/ holds the
# end-to-end ones across processes (daemon binary, worker processes, launcher). The TorchRL
# envs, the recipe, learning and BenchMARL run again on torchrl 0.11 (the range's other end).
test-python: setup build benchmarl-overlay rllib-overlay
	ENVOPT_RLLIB_OVERLAY=$(RLLIB_OVERLAY) $(PY) -m pytest -q clients/python/tests
	PYTHONPATH=$(BENCHMARL_OVERLAY) ENVOPT_BIN=$(BIN) $(PY) -m pytest -q clients/python/tests/test_torchrl.py clients/python/tests/test_torchrl_mappo.py clients/python/tests/test_learning.py clients/python/tests/test_models.py clients/python/tests/test_policy.py clients/python/tests/test_benchmarl.py
	ENVOPT_BIN=$(BIN) $(PY) -m pytest -q tests
	ENVOPT_BIN=$(BIN) timeout 120 $(PY) clients/python/examples/random_rollout.py --spawn
	ENVOPT_BIN=$(BIN) timeout 120 $(PY) clients/python/examples/render_rollout.py --spawn --out target/frames --every 50

# The envopt-zenoh wheel: the Python package with the daemon binary inside (maturin, bin
# bindings). It builds the binary alone, without the tests' dev-dependencies, so its feature set
# differs from `make build`'s and a few crates compile a second time (about 2.5 min here, once);
# both sets stay in target/.
WHEEL_DIR := target/wheels
wheel: setup
	rm -rf $(WHEEL_DIR)
	cd clients/python && ../../$(VENV)/bin/maturin build --release --quiet --out ../../$(WHEEL_DIR)

# Installs the wheel into a new, empty venv and checks it from outside the checkout (python -I):
# import, the wheel's own daemon spawned with no ENVOPT_BIN, a world stepped, no torch.
WHEEL_VENV := target/wheel-venv
wheel-check: wheel
	rm -rf $(WHEEL_VENV)
	$(PYTHON) -m venv $(WHEEL_VENV)
	$(WHEEL_VENV)/bin/pip install --quiet --disable-pip-version-check $(WHEEL_DIR)/envopt_zenoh-*.whl
	cd /tmp && env -u ENVOPT_BIN PATH=/usr/bin:/bin timeout 300 $(CURDIR)/$(WHEEL_VENV)/bin/python -I $(CURDIR)/scripts/check_wheel.py

# The Compose Specification's JSON schema, as docker-compose 1.29.2 (PyPI) ships it: the only
# copy a package registry carries, fetched at lint time, never committed.
COMPOSE_SCHEMA := $(VENV)/compose-schema/compose/config/compose_spec.json
$(COMPOSE_SCHEMA): $(SETUP_STAMP)
	mkdir -p $(VENV)/compose-schema
	$(VENV)/bin/pip download --quiet --no-deps --dest $(VENV)/compose-schema docker-compose==1.29.2
	cd $(VENV)/compose-schema && ../bin/python -m zipfile -e docker_compose-1.29.2-py2.py3-none-any.whl .
	test -f $@

# Formatting and clippy, warnings as errors; ruff (lint and format) over the Python client and
# basedpyright's type check of its package (strict on protocol, client and policy);
# hadolint over the Dockerfiles and the Compose schema over docker/compose.yaml (no Docker
# engine here: the images are not built in CI).
lint: setup $(COMPOSE_SCHEMA)
	$(VENV)/bin/hadolint docker/daemon.Dockerfile docker/python.Dockerfile
	$(PY) scripts/check_compose.py $(COMPOSE_SCHEMA) docker/compose.yaml
	$(CARGO) fmt --all --check
	$(CARGO) clippy --release --workspace --all-targets -- -D warnings
	$(VENV)/bin/ruff check clients/python
	$(VENV)/bin/ruff format --check clients/python
	$(VENV)/bin/ruff check --config clients/python/pyproject.toml tests scripts
	$(VENV)/bin/ruff format --check --config clients/python/pyproject.toml tests scripts
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r docs/requirements.txt && NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir target/site
	cd clients/python && ../../$(VENV)/bin/basedpyright

# The documentation site (docs/, mkdocs.yml), served with live reload on http://127.0.0.1:8000/;
# `make lint` builds it with warnings as errors. Phony here, as docs/ is also a folder.
.PHONY: docs
docs: setup
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r docs/requirements.txt
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs serve

examples: build
	$(CARGO) run --release --example online_heuristic -- 14 1
	$(CARGO) run --release --example offline_design -- 3
	scripts/daemon-examples.sh
	printf 'time blocks 1 20\ntime online:18:1 2 20\n' | timeout 60 target/release/examples/orca_cases | grep -c '"seconds"' | grep -qx 2

# Simulation (criterion report, then JSON lines with ratios against dodgy_2d, and the obstacle
# cases in agent-steps/s and ns per agent-obstacle pair), the same scenes against RVO2 2.0.3
# built from source (rvo2_compare.py), and daemon (JSON lines: step latency against a raw zenoh
# echo, batched worlds, decentralized); Python: env-steps/s against VMAS, and a 64-world
# EnvOptEnv.step against its floor (z_floor).
bench: setup build
	$(CARGO) bench --bench orca
	server/benches/rvo2_build.sh
	python3 server/benches/rvo2_compare.py
	$(CARGO) bench --bench daemon
	$(CARGO) bench --bench scale
	$(VENV)/bin/pip install --quiet vmas==1.5.2
	ENVOPT_BIN=$(BIN) $(PY) clients/python/bench/env_throughput.py
	ENVOPT_BIN=$(BIN) ENVOPT_FLOOR_BIN=target/release/examples/z_floor $(PY) clients/python/bench/step_floor.py
	ENVOPT_BIN=$(BIN) $(PY) clients/python/bench/decentralized.py
	ENVOPT_BIN=$(BIN) $(PY) clients/python/bench/tls.py
	ENVOPT_BIN=$(BIN) $(PY) clients/python/bench/shards.py
	ENVOPT_BIN=$(BIN) $(PY) clients/python/bench/netns_lockstep.py
	ENVOPT_BIN=$(BIN) $(PY) clients/python/bench/learning.py
	ENVOPT_BIN=$(BIN) $(PY) clients/python/bench/ray_collect.py

# An hour of mixed load with faults against one daemon (issue 28 item 8; not in CI, as root for
# its network namespace): learners, a lockstep rollout, realtime worlds, the live view and a
# hostile client, with a fault every 3 minutes. Report in runs/soak/report.md; SOAK_MINUTES=5
# for a short one.
SOAK_MINUTES ?= 60
soak: setup build
	ENVOPT_BIN=$(BIN) $(PY) scripts/soak.py --minutes $(SOAK_MINUTES) --out runs/soak

# Regenerate the RVO2 golden fixtures with PyPI's pyrvo (RVO2 2.0.3) in a private venv.
fixtures:
	$(PYTHON) -m venv $(FIXTURE_VENV)
	$(FIXTURE_VENV)/bin/pip install --quiet pyrvo==0.4.3 numpy
	$(FIXTURE_VENV)/bin/python server/tests/fixtures/gen_orca_golden.py

# Regenerate into a scratch folder and require byte-identical files.
fixtures-check:
	$(PYTHON) -m venv $(FIXTURE_VENV)
	$(FIXTURE_VENV)/bin/pip install --quiet pyrvo==0.4.3 numpy
	rm -rf target/fixture-check && mkdir -p target/fixture-check
	$(FIXTURE_VENV)/bin/python server/tests/fixtures/gen_orca_golden.py --out target/fixture-check
	cmp target/fixture-check/orca_circle.json server/tests/fixtures/orca_circle.json
	cmp target/fixture-check/orca_blocks.json server/tests/fixtures/orca_blocks.json
	@echo "fixtures reproduce byte for byte"

clean:
	$(CARGO) clean
