# Example reproduction job: the quick profile of the thesis sweep, its report as an artifact.
name: reproduce
on:
  workflow_dispatch:
  schedule:
    - cron: "0 3 * * 1"   # Mondays 03:00 UTC
jobs:
  quick-profile:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    env:
      OMP_NUM_THREADS: "1"
      OPENBLAS_NUM_THREADS: "1"
      MKL_NUM_THREADS: "1"
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: install
        run: python3 -m venv .venv && .venv/bin/pip install -q -e .
      - name: sweep (quick profile)
        run: .venv/bin/pirem sweep experiments/thesis.yaml --profile quick --out runs/thesis-quick
      - name: upload the report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: thesis-quick-report
          path: runs/thesis-quick/report/
          if-no-files-found: warn
