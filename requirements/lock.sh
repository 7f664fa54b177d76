#!/usr/bin/env bash
# Rewrites requirements/constraints.txt, the lock of the exact versions the README's quick start
# and .ci/run install (pip -c). It installs exactly what the README installs, without the lock,
# into a fresh virtual environment, and freezes what pip resolved there:
#   bash requirements/lock.sh            # then review `git diff requirements/constraints.txt`,
#                                        # rerun the quick start and the tests, commit both
# The project itself stays out of the lock (--exclude-editable): it is installed from the tree.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${LOCK_VENV:-$(mktemp -d)/venv}"
python -m venv "$venv"
"$venv/bin/python" -m pip install torch==2.13.0 -e ".[test]"
out=requirements/constraints.txt
{
    echo "# The exact versions contact-skills' CI and results run on, as pip constraints:"
    echo "#   pip install -c requirements/constraints.txt torch==2.13.0 -e \".[test]\""
    echo "# Made by requirements/lock.sh in a fresh venv ($("$venv/bin/python" -V), $(uname -m)):"
    echo "# \`pip install torch==2.13.0 -e \".[test]\"\` (the README's install without this file),"
    echo "# then \`pip freeze --exclude-editable\` (the project itself and pip/setuptools stay out)."
    echo "# To update: bash requirements/lock.sh, rerun the quick start and the tests, and commit"
    echo "# this file with the results the new versions change. Do not edit it by hand."
    "$venv/bin/python" -m pip freeze --exclude-editable
} > "$out.tmp"
mv "$out.tmp" "$out"
echo "wrote $out ($(grep -vc '^#' "$out") pins) from $venv"
