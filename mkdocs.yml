site_name: qcar-gym
site_description: >-
  Quarter car with seated driver: exact simulation, ISO 2631 ride metrics, seat/suspension design problems,
  Gymnasium environments, optimisers and a benchmark.
docs_dir: docs
theme:
  name: readthedocs
  navigation_depth: 3
  collapse_navigation: false
# every link and its anchor is checked (mkdocs build --strict fails on a broken one)
validation:
  links:
    anchors: warn
    unrecognized_links: warn
# the Griffe extension of the API pages is code, not a page
exclude_docs: |
  *.py
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            extensions:
              - docs/griffe_rst.py:RstToMarkdown
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_object_full_path: false
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            members_order: source
            merge_init_into_class: true
            heading_level: 2
            filters: ["!^_"]
nav:
  - Home: index.md
  - The model and the paper: model.md
  - Random roads and ISO 2631: roads.md
  - Problems:
      - The Problem contract: problems.md
      - paper: problems/paper.md
      - ride: problems/ride.md
      - robust: problems/robust.md
      - codesign: problems/codesign.md
      - Your own problem: problems/your-own.md
  - Environments: envs.md
  - Control: control.md
  - Optimisers: optimizers.md
  - Benchmark: benchmark.md
  - Multi-objective: multi-objective.md
  - Robust and amortised design: robust-amortised.md
  - Performance: performance.md
  - Reliability: reliability.md
  - API reference:
      - Overview: api/index.md
      - Problems: api/problems.md
      - Built-in problems: api/builtin-problems.md
      - Environments: api/envs.md
      - Control: api/control.md
      - Metrics: api/metrics.md
      - Model: api/model.md
      - References and fronts: api/references.md
      - Optimisers: api/optimizers.md
      - Experiments: api/experiments.md
      - Utilities: api/utils.md
