"""Export of a trained checkpoint to the onnxruntime model bundle the service loads, and back.

bundle.py: the bundle contract: layout, the typed manifest (Manifest, SamplerConfig), verify_bundle (no
torch: the service imports it);
onnx_export.py: `freemotion export` (torch), the checkpoints to ONNX, checked against torch;
onnx_weights.py: a bundle's denoisers read back into torch modules (`freemotion train --init-from`);
cli.py: the export command.
"""
