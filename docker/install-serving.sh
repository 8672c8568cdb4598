#!/bin/sh
# The serving install in two steps, one per stage of the Dockerfile. tests/test_packaging.py runs the same
# two steps in a fresh virtual environment, so what the test installs and starts is what the image holds.
# Both steps use the `python` first on PATH: the image's, or the fresh venv's in the test. Every dependency
# comes from requirements/serve.txt, the hashed lock: pip refuses any file whose sha256 it does not list.
#
#   install-serving.sh wheels SRC WHEELS   wheels of the locked dependencies (hash-checked) and the project's
#                                          wheel, built from SRC, into WHEELS, with the lock; needs the index
#   install-serving.sh install WHEELS      install freemotion from WHEELS alone, without the index
set -eu

usage() {
    echo "usage: $0 wheels SRC WHEELS | install WHEELS" >&2
    exit 2
}

case "${1-}" in
    wheels)
        [ $# -eq 3 ] || usage
        python -m pip --no-input wheel --progress-bar off --require-hashes --wheel-dir "$3" \
            -r "$2/requirements/serve.txt"
        python -m pip --no-input wheel --progress-bar off --no-deps --wheel-dir "$3" "$2"
        cp "$2/requirements/serve.txt" "$3/serve.txt" ;;
    install)
        [ $# -eq 2 ] || usage
        python -m pip --no-input install --progress-bar off --no-index --find-links "$2" --require-hashes \
            -r "$2/serve.txt"
        python -m pip --no-input install --progress-bar off --no-index --find-links "$2" --no-deps freemotion ;;
    *)
        usage ;;
esac
