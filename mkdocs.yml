# The documentation site: `.venv/bin/mkdocs serve` to read it locally, `mkdocs build --strict`
# (part of `make test`) to check it. The pages are the Markdown files of docs/; the API
# reference (docs/api/) is generated from the docstrings by mkdocstrings.
site_name: spt-dgpq
site_description: Safe time-optimal reach-avoid control learning (SPT-CPACE, SPT-DGPQ), an exact time-optimal oracle and certificates
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false

exclude_docs: |
  /_griffe/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - toc.follow
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: false
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            extensions:
              - docs/_griffe/sphinx_roles.py
            show_root_heading: true
            show_root_full_path: true
            show_root_members_full_path: false
            show_source: false
            show_bases: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            merge_init_into_class: true
            members_order: source
            group_by_category: true
            show_category_heading: true
            heading_level: 2
            filters: ["!^_"]
            show_if_no_docstring: false
            summary: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Your own plant: tasks.md
  - The learners and what each guarantees: learner.md
  - The oracle: oracle.md
  - Certificates: certify.md
  - Results: results.md
  - Reliability: reliability.md
  - Benchmarks: benchmarks.md
  - Deviations from the paper: deviations.md
  - Architecture: architecture.md
  - Pictures: pictures.md
  - API reference:
      - api/index.md
      - The package: api/package.md
      - Sets: api/sets.md
      - Tasks: api/tasks.md
      - STL robustness: api/stl.md
      - Rewards: api/rewards.md
      - Bounds: api/bounds.md
      - Environments: api/envs.md
      - Learners: api/learner.md
      - Oracle: api/oracle.md
      - Analysis: api/analysis.md
      - Drawing: api/drawing.md
      - Runs: api/pipeline.md
      - Studies: api/studies.md
