site_name: granjax
site_description: A differentiable material-point driver for granular media, in JAX
repo_url: https://github.com/granjax/granjax
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
nav:
  - Home: index.md
  - Loading programs: program.md
  - Physics and the paper: physics.md
  - Calibration: calibration.md
  - Sensitivity studies: sweep.md
  - Research API: api.md
  - API reference:
      - Laws: reference/laws.md
      - Driver: reference/driver.md
      - Calibration: reference/calibration.md
      - Sweeps: reference/sweep.md
      - Paper: reference/paper.md
      - Runtime and status: reference/runtime.md
