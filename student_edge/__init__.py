"""The RGB-only student safety filter (PyTorch) and its onnxruntime runtime. Built by later issues."""
