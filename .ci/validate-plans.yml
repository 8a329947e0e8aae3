# GitHub Actions: validate every mission file of a repository against its DTMs on each push and pull request.
#
# Copy this file to .github/workflows/validate-plans.yml in the repository that holds the plans. It expects
#   - mission files (*.plan, *.waypoints) anywhere in the repository,
#   - the DTM GeoTIFFs in dtm/ (validate picks, for each plan, the finest DTM that covers it),
# and fails the check when a plan is unsafe (exit 1) or unreadable (exit 2). The JSON report and a figure of
# every failing plan are kept as the run's artifact. Set the limits to your vehicle's (or use --spec FILE).
name: validate mission plans

on:
  push:
    paths: ["**.plan", "**.waypoints", "dtm/**", ".github/workflows/validate-plans.yml"]
  pull_request:
    paths: ["**.plan", "**.waypoints", "dtm/**", ".github/workflows/validate-plans.yml"]

env:
  # What pip installs: the package name if it is on your index, or a git URL / path of nica-mission.
  NICA_MISSION: nica-mission
  LIMITS: --dtm dtm/ --clearance 100 --max-turn 60 --ceiling 4800

jobs:
  validate:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
        with:
          lfs: true            # DTMs are often kept in Git LFS
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install nica-mission
        run: python -m pip install "$NICA_MISSION"
      - name: Validate every plan
        shell: bash
        run: |
          mapfile -d '' plans < <(git ls-files -z -- '*.plan' '*.waypoints')
          if [ "${#plans[@]}" -eq 0 ]; then echo "no mission files"; exit 0; fi
          # shellcheck disable=SC2086  # LIMITS is a list of flags
          nica-mission validate "${plans[@]}" $LIMITS --json validate-report.json
      - name: Draw the failing plans
        if: failure()
        shell: bash
        run: |
          mkdir -p figures
          python - <<'PY' > failing.txt
          import json
          for f in json.load(open("validate-report.json"))["files"]:
              if f["status"] == "violations":
                  print(f["file"])
          PY
          while read -r plan; do
            # shellcheck disable=SC2086
            nica-mission show "$plan" $LIMITS -o "figures/$(basename "$plan").png" || true
          done < failing.txt
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: validate-report
          path: |
            validate-report.json
            figures/
          if-no-files-found: ignore
