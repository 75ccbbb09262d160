#!/usr/bin/env bash
# The Python environment of tests/s3_store.rs: a venv under $HOME/.cache/ropeline/s3-venv (or
# $ROPELINE_S3_VENV) with requirements.txt (moto's S3 server) installed by pip, re-installed only
# when the file changed. Prints the venv's bin folder on stdout; exits non-zero when python3, its
# venv module or the package index is missing, so the test can say so.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
venv=${ROPELINE_S3_VENV:-$HOME/.cache/ropeline/s3-venv}
"$here/../python-venv.sh" "$venv" "$here/requirements.txt"
echo "$venv/bin"
