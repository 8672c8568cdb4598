"""Export of a trained checkpoint to the onnxruntime model bundle the service loads."""
