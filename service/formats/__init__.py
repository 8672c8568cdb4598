"""Motion file formats of the service: JSON, GLB (glTF 2.0 binary) and BVH (encoding.py picks one), GLB and
BVH carrying the rotations of the fitted skeleton (model/kinematics.py)."""
