#!/usr/bin/env bash
# The Python environments of the tests and benches that check ropeline against other tools:
# `python-venv.sh VENV REQUIREMENTS` makes the venv VENV and pip-installs REQUIREMENTS into it,
# again only when that file changed since the last install. Progress goes to stderr; any failure
# (no python3, no venv module, no package index) exits non-zero, so the caller can say so.
set -euo pipefail
venv=$1
requirements=$2
stamp="$venv/.installed-requirements.txt"
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$requirements" "$stamp"; then
    python3 -m venv "$venv" >&2
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$requirements" >&2
    cp "$requirements" "$stamp"
fi
