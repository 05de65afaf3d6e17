# The documentation site: `mkdocs build --strict` (tests/test_docs.py runs it). Offline: no web fonts, no plugin
# that fetches anything; the API pages are generated from the docstrings by mkdocstrings.
site_name: robust_rl
site_description: Action-space adversarial attacks on stable-baselines3 agents, and training agents that resist them.
docs_dir: docs
site_dir: runs/site
strict: true
use_directory_urls: false

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
            show_if_no_docstring: true
            heading_level: 2

markdown_extensions:
  - admonition
  - tables
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

extra_css:
  - stylesheets/extra.css

nav:
  - Home: index.md
  - Quick start: quickstart.md
  - Command line: cli.md
  - Python API:
      - Overview: api/index.md
      - robust_rl.envs: api/envs.md
      - robust_rl.attacks: api/attacks.md
      - robust_rl.stats: api/stats.md
      - robust_rl.algos: api/algos.md
      - robust_rl.agents: api/agents.md
      - robust_rl.security: api/security.md
      - robust_rl.eval: api/eval.md
      - robust_rl.report: api/report.md
      - robust_rl.train: api/train.md
      - robust_rl.leaderboard: api/leaderboard.md
  - Concepts:
      - Threat model and units: threat-model.md
      - Exact snapshots: snapshots.md
      - The attacks: attacks.md
  - Guides:
      - Training and hardening: training.md
      - The zoo: zoo.md
      - The leaderboard: leaderboard.md
      - Safe loading: safe-loading.md
  - Results:
      - The paper, reproduced: paper.md
      - Attack strength and hardened agents: results.md
  - Engineering:
      - Performance: performance.md
      - Testing: testing.md
      - Reproducibility: reproducibility.md

extra:
  generator: false   # no "Made with Material" footer link: the site links to nothing outside the repository
