# The documentation site: `pip install -e '.[docs]'`, then `mkdocs serve` (read it at the
# address it prints) or `mkdocs build --strict` (CI: .ci/run). Pages are docs/**/*.md; the
# tutorials are notebooks/*.ipynb as saved (not executed), added by docs/_hooks/mkdocs_hooks.py;
# reference/cli.md is generated from the `uvms` parser at every build (docs/_hooks/cli_reference.py).
site_name: uvms-jax
site_description: A JAX batch simulator of underwater vehicle-manipulator systems for tuning controller gains
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

hooks:
  - docs/_hooks/mkdocs_hooks.py

# the hooks' own files are not pages; the notebooks and the parser live outside docs/
exclude_docs: |
  /_hooks/
watch:
  - notebooks
  - sweeps
  - uvms_jax
  - tuning

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.details

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      include_source: true
      cache: false
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_toc_entry: true
            heading_level: 2
            members_order: source
            show_signature_annotations: false
            separate_signature: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Tutorials:
      - tutorials/index.md
      # the notebooks of notebooks/, rendered with their saved outputs; a notebook not listed
      # here is added at the end of this section by the hook (list it to give its place and title)
      - Quick start: tutorials/quickstart.ipynb
      - Sweep, then Monte Carlo: tutorials/sweep_and_montecarlo.ipynb
      - Tune S2 by gradient: tutorials/tune_s2.ipynb
      - The realistic plant: tutorials/realistic_plant.ipynb
      - ArduSub on a BlueROV2: tutorials/ardusub_bluerov2.ipynb
  - How-to guides:
      - howto/index.md
      - Bring your model: howto/model.md
      - Bring your controller: howto/controller.md
      - Bring your mission: howto/mission.md
      - Sweep gains: howto/sweep.md
      - Tune gains: howto/tune.md
      - Monte Carlo: howto/montecarlo.md
      - Identify a plant from logs: howto/identify.md
      - Run on several hosts: howto/distributed.md
      - Use the compilation cache: howto/cache.md
      - Tune ArduSub parameters: howto/ardusub.md
  - Explanation:
      - explanation/index.md
      - Physics and how it is checked: explanation/physics.md
      - The paper's Table 1: explanation/table1.md
      - Modelling choices: explanation/modelling.md
      - The realistic plant: explanation/realistic-plant.md
      - Performance: explanation/performance.md
      - How the code is laid out: explanation/architecture.md
      - "Model presets: sources": models.md
  - Reference:
      - reference/index.md
      - Command line: reference/cli.md
      - Input file formats: formats.md
      - Output files: reference/outputs.md
      - Controller protocol: controllers.md
      - Mission files: missions.md
      - Python API: reference/api.md
