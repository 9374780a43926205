"""The deployed perception: ONNX Runtime and numpy, no torch (``python -m ego_lightning.export`` writes its models).

- ``boxes``    h's post-processing (SSD decoding, per-class top-k, NMS) in numpy
- ``runtime``  :class:`OnnxFutureHandPredictor`: g, r+h and h as ONNX Runtime sessions, the K-slot ring buffer

Imports only the ground floor (``classes``, ``utils.errors``) besides numpy and onnxruntime; a test runs it with
torch imports blocked.
"""
