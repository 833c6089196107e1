"""Stereo networks for plpp (PSMNet, SDN) written to export cleanly to ONNX."""
