"""ONNX export of student filters, checked against PyTorch. Built by later issues."""
