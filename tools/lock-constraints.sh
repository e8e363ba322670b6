#!/usr/bin/env bash
# Regenerate constraints.txt: every package of a fresh install of april-jax
# with its plot, web, test and bench extras, at its exact version. The published
# numbers are measured with these versions; reproduce them with
#     pip install -c constraints.txt ".[plot]"
# Usage: tools/lock-constraints.sh   (from anywhere; writes constraints.txt at the root)
set -euo pipefail
cd "$(dirname "$0")/.."
venv=$(mktemp -d "${TMPDIR:-/tmp}/april-lock.XXXXXX")
trap 'rm -rf "$venv"' EXIT
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet ".[plot,web,test,bench]"
tmp=$(mktemp constraints.txt.XXXXXX)
{
  echo "# The exact versions the published numbers were measured with (tools/lock-constraints.sh,"
  echo "# $(date -u +%Y-%m-%d), $("$venv/bin/python" --version), $(uname -m)). Use:"
  echo "#     pip install -c constraints.txt \".[plot]\""
  "$venv/bin/python" -m pip freeze --exclude april-jax
} > "$tmp"
sync "$tmp" 2>/dev/null || sync
mv "$tmp" constraints.txt
echo "wrote constraints.txt ($(grep -vc '^#' constraints.txt) packages)"
