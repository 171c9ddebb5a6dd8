# The documentation site: `mkdocs build --strict` (tests/test_docs.py builds it and runs every
# command example of docs/*.md), `mkdocs serve` to read it while editing. A new page is a file
# in docs/ and one line in nav.
site_name: levtune
site_description: Controller tuning for magnetic levitation
docs_dir: docs
theme:
  name: mkdocs
markdown_extensions:
  - tables
  - fenced_code
  - toc:
      permalink: true
validation:
  omitted_files: warn
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Overview: index.md
  - Conventions: conventions.md
  - "levtune design": design.md
  - The thesis designs: thesis-designs.md
  - Measurement noise: noise.md
  - "levtune fit-inductance": fit-inductance.md
  - Sensorless gap estimation: sensorless.md
  - "levtune sweep-kc": sweep-kc.md
  - "levtune check": check.md
  - "levtune simulate": simulate.md
  - "levtune envelope": envelope.md
  - "levtune tune": tune.md
  - "levtune frf and identify": frf.md
  - "levtune schedule": scheduling.md
  - Scaling out: scaling-out.md
  - "levtune export-header and trace": export-header.md
  - The excitation for measuring on the rig: excitation.md
  - Python API: python-api.md
  - Config reference: config-reference.md
  - Against the documents: documents.md
  - Errata: errata.md
  - Development: development.md
