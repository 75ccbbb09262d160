#!/usr/bin/env bash
# The Python environment of the benches' same-run references (numpy TPS-RPM, ...): a venv under
# $HOME/.cache/ropeline/bench-venv (or $ROPELINE_BENCH_VENV) with bench/requirements.txt installed
# by pip. Re-installs only when requirements.txt changed. Prints the venv's python on stdout; any
# failure (no python3, no venv module, no network) exits non-zero so the bench can say so.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
venv=${ROPELINE_BENCH_VENV:-$HOME/.cache/ropeline/bench-venv}
"$here/../tests/python-venv.sh" "$venv" "$here/requirements.txt"
echo "$venv/bin/python"
