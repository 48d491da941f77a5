site_name: qpservo
site_description: Constrained image-based visual servoing of robot manipulators with QP step solvers
repo_name: qpservo
docs_dir: docs
strict: true
exclude_docs: |
  /make_figures.py
not_in_nav: |
  /figures/seed/summary.md
  /figures/cases/results.md
  /results/

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.follow
  palette:
    - scheme: default
      primary: indigo
      accent: indigo

nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Theory: theory.md
  - Constraints: constraints.md
  - Standard cases: cases.md
  - API reference: api.md
  - Analysis: analysis.md
  - Vision: vision.md
  # Add when the page lands (mkdocs --strict fails on a nav entry whose file is missing):
  - Benchmarks: benchmarks.md
  - Reproducing 2016: reproducing-2016.md

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            filters: ["!^_"]
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true
  - pymdownx.arithmatex:
      generic: true

extra_javascript:
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js
