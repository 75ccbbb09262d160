#!/usr/bin/env bash
# The Python environment of tests/ros2_rosbags.rs: a venv under
# $HOME/.cache/ropeline/rosbags-venv (or $ROPELINE_ROSBAGS_VENV) with requirements.txt (the
# `rosbags` package and its dependencies) installed by pip, again only when that file changed.
# Prints the venv's python on stdout; a failure (no python3, no venv module, no package index)
# exits non-zero so the test can say so.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
venv=${ROPELINE_ROSBAGS_VENV:-$HOME/.cache/ropeline/rosbags-venv}
"$here/../python-venv.sh" "$venv" "$here/requirements.txt"
echo "$venv/bin/python"
