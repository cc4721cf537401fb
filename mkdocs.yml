# The documentation site: `make docs` serves it on http://127.0.0.1:8000/, `make lint` builds it
# with `mkdocs build --strict` into target/site, so that any warning below fails the build.
site_name: envopt
site_description: Environment optimization for multi-agent navigation, a zenoh simulation daemon and its Python client
docs_dir: docs
site_dir: target/site
exclude_docs: |
  requirements.txt

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

# Every kind of broken reference is a warning, and --strict turns warnings into errors: a link
# to a missing page or anchor, a link mkdocs cannot resolve, a page missing from the nav, a nav
# entry without its page.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

nav:
  - Home: index.md
  - Getting started:
      - Two commands: getting-started.md
      - Installing without a checkout: install.md
      - The last demo's report: demo/REPORT.md
  - Simulation:
      - The simulator: simulator.md
      - Scenarios: scenarios.md
      - Controllers: controllers.md
      - Metrics: metrics.md
      - The command line: cli.md
  - The daemon:
      - The daemon: daemon.md
      - The protocol: protocol.md
  - Decentralized rollouts:
      - Workers and the launcher: decentralized.md
      - "The sweep's table": sweep/sweep.md
  - Deployment:
      - Many hosts: deployment.md
      - TLS, mutual TLS and access control: tls-acl.md
      - Leases and quotas: leases.md
      - Worlds over several daemons: spreading.md
      - Training on a cluster (Ray): cluster.md
      - "Measured: TLS, spreading, lockstep": measured.md
      - "Soak: an hour of mixed load with faults": soak.md
  - Python:
      - The Python client: python-client.md
      - Use with…: recipes/index.md
      - SB3 (and SuperSuit): recipes/sb3.md
      - CleanRL: recipes/cleanrl.md
      - TorchRL: recipes/torchrl.md
      - BenchMARL: recipes/benchmarl.md
      - RLlib: recipes/rllib.md
      - The live view: recipes/live-view.md
  - Learning:
      - Learning: learning.md
      - What set the defaults: learning_levers.md
  - Results:
      - Results: results.md
      - Online, 400 000 frames: results_online_400k.md
      - Online, 1 200 000 frames: results_online.md
      - Offline, straight guidance: results_offline.md
      - Offline, evaluated under A*: results_offline_astar.md
      - Offline, the paper-faithful designer: results_offline_paper.md
      - Energy saving: energy/energy.md
      - Energy saving, validation trials: energy/validation/energy.md
      - BenchMARL MAPPO: benchmarl/README.md
      - At scale, 100 and 1 000 obstacles: results/scale/scale.md
      - At scale, three seeds, test trials: results/scale_test/scale_seeds.md
      - At scale, 1 000 obstacles, three seeds, test trials: results/scale_test_1000/scale_seeds.md
      - Each seed:
          - At scale, seed 0: results/scale_test/seed0/scale.md
          - At scale, seed 1: results/scale_test/seed1/scale.md
          - At scale, seed 2: results/scale_test/seed2/scale.md
          - At scale, 1 000, seed 0: results/scale_test_1000/seed0/scale.md
          - At scale, 1 000, seed 1: results/scale_test_1000/seed1/scale.md
          - At scale, 1 000, seed 2: results/scale_test_1000/seed2/scale.md
          - Online 400 000, seed 0: results_online_400k/seed0.md
          - Online 400 000, seed 1: results_online_400k/seed1.md
          - Online 400 000, seed 2: results_online_400k/seed2.md
          - Online 1 200 000, seed 0: results_online/seed0.md
          - Online 1 200 000, seed 1: results_online/seed1.md
          - Online 1 200 000, seed 2: results_online/seed2.md
          - Offline, straight, seed 0: results_offline/seed0.md
          - Offline, straight, seed 1: results_offline/seed1.md
          - Offline, straight, seed 2: results_offline/seed2.md
          - Offline, A*, seed 0: results_offline_astar/seed0.md
          - Offline, A*, seed 1: results_offline_astar/seed1.md
          - Offline, A*, seed 2: results_offline_astar/seed2.md
          - Offline, paper-faithful, seed 0: results_offline_paper/seed0.md
          - Offline, paper-faithful, seed 1: results_offline_paper/seed1.md
          - Offline, paper-faithful, seed 2: results_offline_paper/seed2.md
  - Benchmarks: benchmarks.md
  - Testing: testing.md
  - Project:
      - Layout: layout.md
      - Dependencies, and why: dependencies.md
      - Status: status.md
