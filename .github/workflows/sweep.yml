# A real sweep on demand, on a self-hosted runner (a sweep of the default profile takes
# hours of CPU): pick the preset, the category and the seeds; the report in brief lands
# on the job's summary page and the full report and store are kept as artefacts.
name: sweep
on:
  workflow_dispatch:
    inputs:
      preset:
        description: "sweep preset (bench sweep --help lists them)"
        default: table2
      category:
        description: "category to narrow the preset to"
        default: car
      seeds:
        description: "seeds per cell"
        default: "3"
jobs:
  sweep:
    runs-on: self-hosted
    timeout-minutes: 4320
    steps:
      - uses: actions/checkout@v4
      - name: Set up
        run: make setup
      - name: Sweep
        # the inputs reach the shell as variables, never pasted into the script
        env:
          PRESET: ${{ inputs.preset }}
          CATEGORY: ${{ inputs.category }}
          SEEDS: ${{ inputs.seeds }}
        run: |
          .venv/bin/bench sweep "$PRESET" --category "$CATEGORY" --seeds "$SEEDS"
          .venv/bin/bench report "$PRESET" --summary >> "$GITHUB_STEP_SUMMARY"
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: sweep-${{ inputs.preset }}
          path: |
            reports/
            results/
