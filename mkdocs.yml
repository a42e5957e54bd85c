# posekit documentation: `.venv/bin/mkdocs serve` (live preview on http://127.0.0.1:8000) or
# `.venv/bin/mkdocs build --strict` (the site in site/; CI runs it through tests/docs/test_mkdocs_build.py).
# Offline-friendly: no web fonts, no analytics, no external assets.
site_name: posekit
site_description: Where a robot is and where things are — pose estimation, SLAM, maps and object pose in Python.
repo_url: https://github.com/posekit/posekit
edit_uri: ""
docs_dir: docs
site_dir: site
strict: true
validation:
  nav:
    omitted_files: warn        # a new docs/*.md must be added to the nav below
  links:
    anchors: warn
    unrecognized_links: warn

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            show_if_no_docstring: false
            merge_init_into_class: true

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - attr_list

exclude_docs: |
  gen_settings.py
  hooks.py

hooks:
  - docs/hooks.py

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Settings: settings.md
  - Guides:
      - Architecture: architecture.md
      - File formats: formats.md
      - Trajectory evaluation: trajectory_evaluation.md
      - Pose graphs and the global optimum: pose_graph_global_optimum.md
      - Folders of scans: scan_folders.md
      - 3D LiDAR: lidar3d.md
      - 3D LiDAR maps: lidar3d_map.md
      - UAV in real buildings: uav_worlds.md
      - Objects: objects.md
      - Places: places.md
      - Reliability: reliability.md
      - Scale: scale.md
  - API reference:
      - Overview: api/index.md
      - posekit.io: api/io.md
      - posekit.graph: api/graph.md
      - posekit.geometry: api/geometry.md
      - posekit.types: api/types.md
      - posekit.eval: api/eval.md
      - posekit.registration: api/registration.md
      - posekit.odometry: api/odometry.md
      - posekit.fusion: api/fusion.md
      - posekit.slam: api/slam.md
      - posekit.mapping: api/mapping.md
      - posekit.uav: api/uav.md
      - posekit.sim: api/sim.md
      - posekit.vision: api/vision.md
      - posekit.places: api/places.md
      - posekit.recognition: api/recognition.md
      - posekit.objpose: api/objpose.md
      - posekit.apps: api/apps.md
      - posekit.config and errors: api/config.md
