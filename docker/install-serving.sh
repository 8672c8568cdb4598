#!/bin/sh
# The serving install in two steps, one per stage of the Dockerfile. tests/test_packaging.py runs the same
# two steps in a fresh virtual environment, so what the test installs and starts is what the image holds.
# Both steps use the `python` first on PATH: the image's, or the fresh venv's in the test.
#
#   install-serving.sh wheels SRC WHEELS   the project's wheel, built from SRC, and wheels of its base
#                                          dependencies (no extras, so no torch) into WHEELS; needs the index
#   install-serving.sh install WHEELS      install freemotion from WHEELS alone, without the index
set -eu

usage() {
    echo "usage: $0 wheels SRC WHEELS | install WHEELS" >&2
    exit 2
}

case "${1-}" in
    wheels)
        [ $# -eq 3 ] || usage
        python -m pip --no-input wheel --progress-bar off --wheel-dir "$3" "$2" ;;
    install)
        [ $# -eq 2 ] || usage
        python -m pip --no-input install --progress-bar off --no-index --find-links "$2" freemotion ;;
    *)
        usage ;;
esac
