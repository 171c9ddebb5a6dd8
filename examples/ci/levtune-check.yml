# GitHub Actions: run `levtune check` on the actuator configs a pull request changes.
#
# Copy to .github/workflows/levtune-check.yml in the firmware repository and adjust the three
# variables below. The job fails when a changed config is invalid (exit 2), misses one of its
# [requirements] or the built-in defaults (exit 1), or when its committed C header differs from
# what `levtune export-header` generates (exit 1, unified diff in the log). Findings appear as
# annotations on the TOML line concerned; the JUnit report is uploaded as an artifact (and can
# be shown as a check run by any JUnit reporter action).
name: levtune check

on:
  pull_request:
    paths:
      - "configs/**.toml"
      - "include/levtune/**"
      - ".github/workflows/levtune-check.yml"

permissions:
  contents: read

env:
  CONFIG_DIR: configs            # where the actuator configs live
  HEADER_DIR: include/levtune    # where the generated headers are committed
  LEVTUNE: "levtune==0.1.0"      # pin the levtune that generated the committed headers

jobs:
  check:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
        with:
          fetch-depth: 0         # the base commit is needed for the diff

      - uses: actions/setup-python@v5
        with:
          python-version: "3.12"

      - name: Install levtune
        run: python -m pip install "$LEVTUNE"

      - name: Configs changed by this pull request
        id: changed
        env:
          BASE: ${{ github.event.pull_request.base.sha }}
        run: |
          git diff --name-only --diff-filter=d "$BASE"...HEAD -- "$CONFIG_DIR/*.toml" > changed.txt
          # A hand-edited header can drift from any config: then check them all.
          if git diff --name-only "$BASE"...HEAD -- "$HEADER_DIR" | grep -q .; then
            echo "$CONFIG_DIR" > changed.txt
          fi
          echo "count=$(grep -c . changed.txt || true)" >> "$GITHUB_OUTPUT"
          cat changed.txt

      - name: levtune check (annotations)
        if: steps.changed.outputs.count != '0'
        run: |
          mapfile -t paths < changed.txt
          levtune check "${paths[@]}" --headers "$HEADER_DIR" --format github

      - name: levtune check (JUnit report)
        if: always() && steps.changed.outputs.count != '0'
        run: |
          mapfile -t paths < changed.txt
          levtune check "${paths[@]}" --headers "$HEADER_DIR" --format junit --output levtune-check.xml

      - name: Upload the JUnit report
        if: always() && steps.changed.outputs.count != '0'
        uses: actions/upload-artifact@v4
        with:
          name: levtune-check-junit
          path: levtune-check.xml
          if-no-files-found: ignore
