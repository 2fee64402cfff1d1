# The docs site: `make docs` builds it into site/ (opens from site/index.html, no server,
# no network). Generated content comes from docs/gen (hooks and macros); a new page is
# one line under nav (or, for a page another branch adds, one line of OPTIONAL_PAGES in
# docs/gen/hooks.py, which lists it only once it exists).
site_name: soft-shape-envs
site_description: Shape control of a PyElastica soft arm - Gymnasium envs, Koopman-MPC and RL baselines
docs_dir: docs
site_dir: site
use_directory_urls: false
strict: true
exclude_docs: |
  gen/
  screenshots/

theme:
  name: material
  font: false          # no Google Fonts: the site loads nothing from the network
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: indigo

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_if_no_docstring: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true

hooks:
  - docs/gen/hooks.py

extra_css:
  - stylesheets/extra.css

extra:
  generator: false     # no "Made with Material" link in the footer

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments:
      - Tasks, spaces and reward: environments.md
      - Perturbations: perturbations.md
      - The vector env: vector-env.md
      - Physics backends and discretisation: physics.md
  - Koopman-MPC:
      - Identification, lifts and control: koopman.md
      - Settings and their measurements: koopman-mpc.md
  - RL baselines: rl.md
  - Results:
      - Paper reproduction: results/paper.md
      - Leaderboard: results/leaderboard.md
      - Robustness grid: results/robustness.md
      - Speed: results/speed.md
  - Benchmark:
      - Protocol and submitting a row: protocol.md
      - Statistics and identification seeds: leaderboard-statistics.md
      - The leaderboard page: leaderboard-page.md
  - Datasets and policies: datasets.md
  - Extending: extending.md
  - API reference:
      - soft_shape_envs: api/soft_shape_envs.md
      - agents: api/agents.md
  - Project:
      - Env versioning: versioning.md
      - Changelog: changelog.md
      - Citing: citing.md
      - Development: development.md
