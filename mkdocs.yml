site_name: omniform_env
site_description: Omnidirectional vision-based multi-robot formation control as a PettingZoo / Gymnasium environment
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
hooks:
  - docs/hooks/omniform_pages.py
exclude_docs: |
  hooks/
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Scenarios:
      - scenarios/index.md
      - V-formation: scenarios/v_formation.md
      - Column: scenarios/column.md
      - Wedge: scenarios/wedge.md
      - Random leader: scenarios/random_leader.md
  - Observations and the sensor: observations.md
  - Camera images: images.md
  - The paper and its errata: paper.md
  - Perception and segmentation: perception.md
  - The reference policy: reference-policy.md
  - Training and comparing: training.md
  - Checkpoints: checkpoints.md
  - The RL ecosystem: ecosystem.md
  - Learned policies:
      - learned-policies.md
      - On vision observations: learned_vision.md
      - On the V-formation: learned_v_formation.md
  - Speed: speed.md
  - Backends: backends.md
  - Reliability: reliability.md
  - Architecture: architecture.md
  - Results: results/index.md
  - API reference: api.md
  - Changelog: changelog.md
