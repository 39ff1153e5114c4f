"""Deployment: the real-time loop, command sources, ONNX export. Imports no training code."""
