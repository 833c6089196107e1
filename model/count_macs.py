#!/usr/bin/env python3
"""Multiply-accumulates of the convolutions of an ONNX model at 1248x384
(batch 1), by ONNX shape inference: model/README.md, "the physical bound".
Layers whose weights are not initializers (computed in the graph) are
named and left out.

  $PY model/count_macs.py models/psmnet_kitti2015_conv3d.onnx
"""
import math
import sys

import onnx
from onnx import shape_inference


def main():
    m = onnx.load(sys.argv[1])
    for i in m.graph.input:
        d = i.type.tensor_type.shape.dim
        if len(d) == 4:
            d[0].dim_value, d[2].dim_value, d[3].dim_value = 1, 384, 1248
    m = shape_inference.infer_shapes(m)
    g = m.graph
    shapes = {
        v.name: [x.dim_value for x in v.type.tensor_type.shape.dim]
        for v in list(g.value_info) + list(g.output) + list(g.input)
    }
    weights = {t.name: list(t.dims) for t in g.initializer}
    macs = {}
    for n in g.node:
        if n.op_type not in ("Conv", "ConvTranspose"):
            continue
        w, out = weights.get(n.input[1]), shapes.get(n.output[0])
        if not w or not out or 0 in out:
            print("left out:", n.name)
            continue
        if n.op_type == "Conv":
            mac = math.prod(out) * math.prod(w[1:])
        else:
            mac = math.prod(shapes[n.input[0]]) * math.prod(w[1:])
        key = f"{n.op_type} {len(w) - 2}D"
        macs[key] = macs.get(key, 0) + mac
    for k, v in sorted(macs.items()):
        print(f"{k}: {v / 1e9:.1f} GMAC")
    print(f"total: {sum(macs.values()) / 1e9:.1f} GMAC")


if __name__ == "__main__":
    main()
