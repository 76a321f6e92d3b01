site_name: schedgen
site_description: Gain-scheduled model-following LQR PI design over a flight envelope
docs_dir: docs
site_dir: build/site
strict: true
nav:
  - Home: index.md
  - Python API:
      - Overview: api/index.md
      - Schedules and lookup: api/schedule.md
      - Pipeline: api/pipeline.md
      - Models: api/models.md
      - Configuration: api/config.md
      - Design: api/design.md
      - Margins and check: api/analysis.md
      - Export (C, plots, report, python-control): api/export.md
      - Errors: api/errors.md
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
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
markdown_extensions:
  - toc:
      permalink: true
  - admonition
