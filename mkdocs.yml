# The docs site: `pip install -e ".[docs]"`, then `mkdocs build --strict` (what CI checks) or `mkdocs serve`.
site_name: synthgen
site_description: Synthetic RGB + metric depth training data from photogrammetry meshes, rendered with Blender
docs_dir: docs
site_dir: site
theme:
  name: readthedocs
  navigation_depth: 3
extra_css:
  - css/extra.css
nav:
  - Home: index.md
  - Using synthgen:
      - Rendering: rendering.md
      - Meshes: meshes.md
      - The dataset contract: dataset.md
      - Look before and after: preview.md
      - See it in 3D: view.md
      - Cameras and lenses: cameras.md
      - Camera effects: camera-effects.md
      - Texture resolution: texture-resolution.md
      - Real flights: real-flights.md
      - Sequences: sequences.md
      - Replay a real flight: replay.md
      - Export: export.md
      - Training: training.md
      - Radar: radar.md
      - LiDAR: lidar.md
      - Labels: labels.md
      - Scale-out: scale-out.md
      - Python API: python-api.md
      - Performance: performance.md
      - Troubleshooting: troubleshooting.md
  - Developing synthgen: developing.md
markdown_extensions:
  - tables
  - fenced_code
  - admonition
  - toc:
      permalink: true
# Everything a strict build should fail on: a page left out of the nav, a link to a missing page or
# to an anchor no heading has, an absolute link.
validation:
  omitted_files: warn
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
