site_name: contourdtm
site_description: Contour lines to a medial-axis TIN and a gridded DTM (Christensen, Fitting a Triangulation to Contour Lines)
docs_dir: docs
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  *.py
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            members_order: source
            filters: ["!^_"]
            show_root_heading: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            heading_level: 1
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
nav:
  - Home: index.md
  - Install: install.md
  - Command line: cli.md
  - Repairs: repairs.md
  - Architecture: architecture.md
  - Python API:
      - Overview: api/index.md
      - contours: api/contours.md
      - faces: api/faces.md
      - axis: api/axis.md
      - heights: api/heights.md
      - relief: api/relief.md
      - tin: api/tin.md
      - smooth: api/smooth.md
      - gridspec: api/gridspec.md
      - raster:
          - Overview: api/raster/index.md
          - gridding: api/raster/gridding.md
          - tiles: api/raster/tiles.md
          - window: api/raster/window.md
          - sample: api/raster/sample.md
          - ranges: api/raster/ranges.md
          - fit: api/raster/fit.md
          - burn: api/raster/burn.md
          - drainage: api/raster/drainage.md
      - grid (former module): api/grid.md
      - tiles (former module): api/tiles.md
      - pipeline: api/pipeline.md
      - spots: api/spots.md
      - checks: api/checks.md
      - repair: api/repair.md
      - io: api/io.md
      - qc: api/qc.md
      - xr: api/xr.md
      - derive: api/derive.md
      - offsets: api/offsets.md
      - errors: api/errors.md
  - Method: method.md
  - Gallery: gallery.md
  - Accuracy: accuracy.md
  - Scale: scale.md
  - Benchmarks: benchmarks.md
