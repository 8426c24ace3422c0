# The documentation site: `pip install -e '.[docs]'`, then `mkdocs serve` (or `mkdocs build --strict`, as CI does).
site_name: atls
site_description: Online trajectory scaling of robot manipulators, the ATLS filter in MuJoCo
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Command line: cli.md
  - Robots: robots.md
  - Scalers and peers: scalers.md
  - Sweeps: sweeps.md
  - The benchmark: bench.md
  - Third order: third_order.md
  - From Python: python.md
  - Extending: extending.md
  - The filter: filter.md
  - Performance: performance.md
  - Architecture: architecture.md
