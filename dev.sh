#!/usr/bin/env bash
# One entry point for a fresh machine: creates .venv, installs the project, then
#   ./dev.sh demo [auv demo options]   flies the paper mission: simulator + autopilot + live telemetry
#   ./dev.sh test [pytest options]     runs the test suite (what CI runs)
#   ./dev.sh fast [pytest options]     unit and model tiers only: the inner loop of development
#   ./dev.sh fuzz [options]            the fuzz campaign: 10^5 cases per fuzz target (benchmarks/fuzz.py --help)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$here"
python="${PYTHON:-python3}"
venv="$here/.venv"
stamp="$venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)"
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
if [ ! -f "$stamp" ]; then
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -e ".[test]"
  rm -f "$venv"/.installed-*
  touch "$stamp"
fi
# Test files run in parallel, a file's tests on one worker (their shared processes and fixtures
# stay together), one worker more than the cores, up to 4: SITL tests spend part of their time
# waiting on real-time flights and wall-clock timeouts, which the extra worker fills (on 2 cores:
# 7 min 14 s against 8 min 44 s with two). `-n 0` after the command runs them serially.
cores="$(nproc 2>/dev/null || echo 2)"
workers=$(( cores + 1 < 4 ? cores + 1 : 4 ))
parallel="-n $workers --dist loadfile"
cmd="${1:-demo}"
shift || true
case "$cmd" in
  demo) exec "$venv/bin/auv" demo "$@" ;;
  test) exec "$venv/bin/python" -m pytest $parallel "$@" ;;
  fast) exec "$venv/bin/python" -m pytest $parallel -m "unit or model" "$@" ;;
  fuzz) exec "$venv/bin/python" benchmarks/fuzz.py "$@" ;;
  *) echo "usage: ./dev.sh demo|test|fast|fuzz [options]" >&2; exit 2 ;;
esac
