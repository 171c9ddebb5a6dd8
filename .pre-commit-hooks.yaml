# pre-commit hook definitions of levtune (https://pre-commit.com). In a firmware repository:
#
#   repos:
#     - repo: https://github.com/<owner>/levtune
#       rev: v0.1.0
#       hooks:
#         - id: levtune-check
#           args: [--headers, include/levtune]   # optional: also gate the committed headers
#           files: ^configs/.*\.toml$           # where your actuator configs live
- id: levtune-check
  name: levtune check
  description: >-
    Check actuator configs against their [requirements] (phase and gain margins, ISO 14839-3
    zone, stability, ...) on the loop as the MCU runs it; with --headers DIR also require the
    committed C headers to be up to date.
  entry: levtune check
  language: python
  files: ^configs/.*\.toml$
  types: [toml]
  require_serial: true
