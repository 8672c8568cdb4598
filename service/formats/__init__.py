"""Motion file formats of the service: GLB (glTF 2.0 binary) and BVH, both fitted to the joint positions."""
