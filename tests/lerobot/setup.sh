#!/usr/bin/env bash
# The Python environment of tests/lerobot_export.rs: a venv under
# $HOME/.cache/ropeline/lerobot-venv (or $ROPELINE_LEROBOT_VENV) with requirements.txt (pyarrow,
# pandas) installed by pip, and requirements-datasets.txt (Hugging Face `datasets`) where it
# installs. Re-installs only when a requirements file changed; a failed `datasets` install is
# remembered for the same file, so it is not retried on every run. Prints the venv's python on
# stdout; a failure of the required part (no python3, no venv module, no package index) exits
# non-zero so the test can say so.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
venv=${ROPELINE_LEROBOT_VENV:-$HOME/.cache/ropeline/lerobot-venv}
"$here/../python-venv.sh" "$venv" "$here/requirements.txt"
optional="$venv/.installed-requirements-datasets.txt"
failed="$venv/.failed-requirements-datasets.txt"
if ! cmp -s "$here/requirements-datasets.txt" "$optional" && ! cmp -s "$here/requirements-datasets.txt" "$failed"; then
    if "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements-datasets.txt" >&2; then
        cp "$here/requirements-datasets.txt" "$optional"
        rm -f "$failed"
    else
        echo "setup: Hugging Face datasets did not install; the test checks without it" >&2
        cp "$here/requirements-datasets.txt" "$failed"
    fi
fi
echo "$venv/bin/python"
