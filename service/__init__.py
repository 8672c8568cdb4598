"""The torch-free inference service (HTTP app, validation, admission, batcher, output formats) and the
`freemotion` command line."""
