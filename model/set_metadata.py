#!/usr/bin/env python3
"""Set (or with an empty value remove) metadata_props keys of an ONNX model.

The graph and weights are copied unchanged. Used for the keys a measurement
or a second file adds after the export: `bf16_gate` (examples/backend_gate.rs
passed) and `openvino_variant` (the file name, in the same folder, of the
same network as a graph OpenVINO runs faster).

  python model/set_metadata.py models/psmnet_kitti2015.onnx openvino_variant=psmnet_kitti2015_conv3d.onnx
  python model/set_metadata.py MODEL.onnx bf16_gate= --out OTHER.onnx    # remove a key
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import onnx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plpp_models.weights import sha256_file  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model")
    ap.add_argument("pairs", nargs="+", metavar="KEY=VALUE")
    ap.add_argument("--out", help="write here instead of in place")
    args = ap.parse_args()
    m = onnx.load(args.model)
    props = {p.key: p.value for p in m.metadata_props}
    order = [p.key for p in m.metadata_props]
    for pair in args.pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"{pair!r}: expected KEY=VALUE")
        if value:
            if key not in props:
                order.append(key)
            props[key] = value
        else:
            props.pop(key, None)
    del m.metadata_props[:]
    for k in order:
        if k in props:
            e = m.metadata_props.add()
            e.key, e.value = k, props[k]
    onnx.checker.check_model(m)
    out = Path(args.out or args.model)
    onnx.save(m, str(out))
    print(f"wrote {out} sha256 {sha256_file(out)}")


if __name__ == "__main__":
    main()
