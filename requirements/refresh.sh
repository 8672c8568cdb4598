#!/bin/sh
# Re-resolve the two lock files from pyproject.toml's ranges, with the sha256 of every file pip may
# install. Run it after changing a dependency in pyproject.toml, or to take newer releases inside the
# ranges; then run the test suite (.ci/run) on the new locks before committing them.
#
#   sh requirements/refresh.sh            # needs the package index; uses a throw-away venv for pip-tools
#
# serve.txt  the base dependencies (what `freemotion serve` and the Docker image need; no torch)
# ray.txt    the base dependencies with the ray extra (`freemotion serve --ray`, a Ray cluster's image)
# dev.txt    the base dependencies with the train and dev extras (what the test suite needs; dev takes ray)
# torch resolves to the machine's local CPU build (torch==2.13.0+cpu, found through pip's find-links), so
# run this on a machine of the project's kind.
set -eu
cd "$(dirname "$0")/.."
tools=$(mktemp -d)
trap 'rm -rf "$tools"' EXIT
python3 -m venv "$tools"
"$tools/bin/pip" install --quiet --upgrade pip "pip-tools>=7.5,<8"
compile() {
    "$tools/bin/pip-compile" --quiet --generate-hashes --strip-extras --allow-unsafe --no-emit-find-links --no-emit-index-url \
        --output-file "$@" pyproject.toml
}
compile requirements/serve.txt
[ -f requirements/ray.txt ] || cp requirements/serve.txt requirements/ray.txt  # a new lock starts from serve's pins
compile requirements/ray.txt --extra ray
compile requirements/dev.txt --extra train --extra dev
