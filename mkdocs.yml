site_name: alice-il
site_description: Imitation learning under feedback-driven covariate shift, and the benchmark of its three regimes
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: material
  font: false  # the system's fonts: the site asks no other host
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - tools/mkdocs_hooks.py
extra_javascript:
  - javascripts/sortable.js
markdown_extensions:
  - admonition
  - attr_list
  - toc:
      permalink: true
  - tables
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            docstring_style: google
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The three regimes: concepts/regimes.md
      - Metrics: concepts/metrics.md
      - Presets and diagnose: concepts/presets.md
      - The protocol of seeds: concepts/protocol.md
  - Environments:
      - Toy MDPs: envs/toys.md
      - Yellow light: envs/yellow-light.md
      - MuJoCo tier: envs/mujoco.md
  - Algorithms:
      - Overview: algorithms/index.md
      - BC and BC+H: algorithms/bc.md
      - DAgger: algorithms/dagger.md
      - DART: algorithms/dart.md
      - GAIL: algorithms/gail.md
      - AIRL: algorithms/airl.md
      - Reset-based IRL: algorithms/reset-irl.md
      - IQ-Learn: algorithms/iq-learn.md
      - SQIL: algorithms/sqil.md
      - alice (the default): algorithms/alice.md
      - ALICE-Cov: algorithms/alice-cov.md
      - ALICE-FAIL: algorithms/alice-fail.md
      - ALICE-Cov-FAIL: algorithms/alice-cov-fail.md
      - Density ratios: algorithms/density.md
  - Results: results.md
  - Guides:
      - Your algorithm: guides/your-algorithm.md
      - Your env and expert: guides/experts.md
      - Your dataset: guides/datasets.md
      - Suites: guides/suites.md
      - Reports: guides/reports.md
      - On a cluster: guides/cluster.md
  - Reference:
      - Rows you can trust: reference/rows.md
      - Speed: reference/speed.md
      - Command line: reference/cli.md
      - Python API: reference/api.md
  - Studies: studies/
  - Changelog: changelog.md
