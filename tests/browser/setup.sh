#!/usr/bin/env bash
# The headless browser of the report's browser test: prints the path of Debian's `chromium`,
# installing the package with apt-get first where it is missing and this user may install.
# Progress goes to stderr; where no browser can be had it says why and exits non-zero, so the
# test can say so and skip.
set -euo pipefail
for name in chromium chromium-browser; do
    if path=$(command -v "$name"); then
        echo "$path"
        exit 0
    fi
done
if ! command -v apt-get >/dev/null; then
    echo "no chromium on PATH and no apt-get to install it (install Debian's chromium package)" >&2
    exit 1
fi
if [ "$(id -u)" -ne 0 ]; then
    echo "no chromium on PATH, and installing it needs root: sudo apt-get install chromium" >&2
    exit 1
fi
if ! apt-get install -y --no-install-recommends chromium >&2; then
    apt-get update >&2 && apt-get install -y --no-install-recommends chromium >&2 || {
        echo "apt-get could not install chromium (no package index reachable?)" >&2
        exit 1
    }
fi
command -v chromium
