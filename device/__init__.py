"""FaceAR device: a 2-D camera in, ARKit-style blendshape weights and head rotation out."""

__version__ = "0.1.0"
