#!/usr/bin/env bash
# The README's test command: install ects with its test extras, then run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install -q -e ".[test]"
python -m pytest -p no:cacheprovider "$@"
