site_name: qpservo
site_description: Constrained image-based visual servoing of robot manipulators with QP step solvers
repo_name: qpservo
docs_dir: docs
strict: true
# The generated results (benchmark summaries, tables) are not pages of their own: the pages that show
# them include them with pymdownx.snippets, which reads them from disk.
exclude_docs: |
  /make_figures.py
  /hooks/
  /results/**/*.md
  /figures/**/*.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
hooks:
  - docs/hooks/offline_assets.py

theme:
  name: material
  # no Google Fonts: the site renders behind a firewall (system fonts, maths from assets/mathjax)
  font: false
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.follow
    # the page's contents in the left sidebar: one sidebar, so a 100-character code line and a
    # 7-column table fit at 1280 px without a horizontal scroll
    - toc.integrate
  palette:
    - scheme: default
      primary: indigo
      accent: indigo

nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Your robot, your camera: your-robot.md
  - Tuning and results: tuning.md
  - Theory: theory.md
  - Constraints: constraints.md
  - Standard cases: cases.md
  - Analysis: analysis.md
  - Tracking a moving target: tracking.md
  - Vision: vision.md
  - Reliability: reliability.md
  - Benchmarks: benchmarks.md
  - Reproducing 2016: reproducing-2016.md
  - API reference:
      - Overview: api.md
      - qpservo.camera: api/camera.md
      - qpservo.robot: api/robot.md
      - qpservo.models: api/models.md
      - qpservo.task: api/task.md
      - qpservo.bounds: api/bounds.md
      - qpservo.limits: api/limits.md
      - qpservo.terms: api/terms.md
      - qpservo.solvers: api/solvers.md
      - qpservo.controller: api/controller.md
      - qpservo.sequences: api/sequences.md
      - qpservo.measurement: api/measurement.md
      - qpservo.estimation: api/estimation.md
      - qpservo.sim: api/sim.md
      - qpservo.trace: api/trace.md
      - qpservo.plotting: api/plotting.md
      - qpservo.animation: api/animation.md
      - qpservo.analysis: api/analysis.md
      - qpservo.vision: api/vision.md
      - qpservo.errors: api/errors.md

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
            line_length: 100
            show_signature_annotations: true
            signature_crossrefs: true
            filters: ["!^_"]
            # one page per module: the module is the page's title, its members the sections
            heading_level: 1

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

extra_css:
  - stylesheets/extra.css

extra_javascript:
  - javascripts/mathjax.js
  - assets/mathjax/tex-chtml-full.js
