site_name: boss
site_description: Bootstrap Your Own Skills (BOSS) as a distributed actor-learner system
docs_dir: docs
site_dir: site
strict: true
theme:
  name: readthedocs  # built into mkdocs; its assets are local, so the site works offline
exclude_docs: |
  gen_pages.py
  results/**/NOTES.md
plugins:
  - search
  - gen-files:
      scripts: [docs/gen_pages.py]
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
validation:
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Architecture: architecture.md
  - Scenes:
      - The household: household.md
      - The Jaco kitchen: kitchen.md
  - The pipeline:
      - Pretraining: pretraining.md
      - The LLM service: llm.md
      - Bootstrapping: bootstrapping.md
      - Episode logs and the viewer: episode-logs.md
  - Running on a cluster: cluster.md
  - Reliability: reliability.md
  - Scaling and benchmarks:
      - Scaling: scaling.md
      - Benchmarks: benchmarks.md
  - Results:
      - Comparing methods: reports.md
      - All results folders: results/index.md
  - Departures from the paper: departures.md
  - CLI reference: reference/cli.md
