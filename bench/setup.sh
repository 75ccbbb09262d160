#!/usr/bin/env bash
# The Python environment of the benches' same-run references (numpy TPS-RPM, ...): a venv under
# $HOME/.cache/ropeline/bench-venv (or $ROPELINE_BENCH_VENV) with bench/requirements.txt installed
# by pip. Re-installs only when requirements.txt changed. Prints the venv's python on stdout; any
# failure (no python3, no venv module, no network) exits non-zero so the bench can say so.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
venv=${ROPELINE_BENCH_VENV:-$HOME/.cache/ropeline/bench-venv}
stamp="$venv/.installed-requirements.txt"
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$here/requirements.txt" "$stamp"; then
    python3 -m venv "$venv" >&2
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements.txt" >&2
    cp "$here/requirements.txt" "$stamp"
fi
echo "$venv/bin/python"
