site_name: scmarl
site_description: >-
  Semi-centralized multi-agent RL irrigation scheduling on a batched, differentiable
  Richards-equation solver (after Agyeman, Decardi-Nelson, Liu & Shah).
docs_dir: docs
site_dir: site
strict: true

# Every link between pages, and every #anchor, must resolve (strict turns these into errors).
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: teal
    accent: light green

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # Many docstrings group parameters ("a, b: as in run") or leave their types to
              # the signature; neither is an error in these docstrings.
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: false
            heading_level: 2

nav:
  - Home: index.md
  - Architecture: architecture.md
  - The model: model.md
  - Soil-water physics: physics.md
  - The TorchRL environment: env.md
  - Training: training.md
  - Sweeps on Ray: sweep.md
  - Fields of many zones: zones.md
  - Season-long evaluation: evaluation.md
  - Advising a real field: advice.md
  - Field data formats: field_data.md
  - Perfect-information oracle: oracle.md
  - Reproducing the paper: reproduction.md
  - Reliability and security: reliability.md
  - Dashboards (W&B, TensorBoard): dashboards.md
  - Tutorials:
      - SCMARL in your own TorchRL loop: tutorials/torchrl_loop.md
      - Your own field and weather: tutorials/own_field_and_weather.md
      - Scheduling your own field: tutorials/your_field_every_morning.md
  - API reference:
      - reference/index.md
      - Settings: reference/settings.md
      - Physics: reference/physics.md
      - Fields: reference/field.md
      - Environment: reference/envs.md
      - Agents: reference/modules.md
      - PPO: reference/losses.md
      - Training: reference/training.md
      - Evaluation: reference/evaluation.md
      - Estimation: reference/estimation.md
      - Schedulers: reference/schedulers.md
      - Advice: reference/advice.md
