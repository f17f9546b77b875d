# The README's set-up and its command for every test (what .ci/run runs), then a smoke sweep whose report in brief lands on
# the job's summary page; the reports and the tracking store are kept as artefacts.
name: ci
on:
  push:
  pull_request:
jobs:
  test:
    runs-on: ubuntu-24.04
    timeout-minutes: 90
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Set up
        run: |
          sudo apt-get update -qq
          sudo apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libglx-mesa0 libosmesa6 libassimp5
          make setup
      - name: Test
        run: make test-all
      - name: Smoke sweep
        run: |
          .venv/bin/bench sweep smoke --methods regression,ours --seeds 3 --name ci
          .venv/bin/bench report ci --summary >> "$GITHUB_STEP_SUMMARY"
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: reports-and-store
          path: |
            reports/
            results/
