"""SDN (stereo depth network, Pseudo-LiDAR++ style) on the PSMNet backbone.

The PSMNet concatenation cost volume over 48 quarter-resolution disparities
[N, 2C, 48, H/4, W/4] is re-sampled onto depth planes before the 3D
convolutions: plane z (metres) sits at quarter-resolution disparity
fb / (4 z) (fb = focal x baseline at the input resolution), and linear
interpolation along the disparity axis is one MatMul with an interpolation
matrix [N, P, 48] built from fb (planes beyond the 48 disparities get zeros).
Reference set-up: 40 planes 2..80 m at 1/4 resolution; the final cost is
upsampled (trilinear, align_corners=True) to 80 planes at full resolution and
regressed by soft-argmin over depths 1..80 m. Trained with smooth-L1 on depth.

All layers are PSMNet's (``self.psm``), so PSMNet weights initialise it.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .psmnet import PSMNet, build_cost_volume, Normalize


def interp_matrix(fb, planes, ndisp: int):
    """[N, P, ndisp]: row p linearly interpolates the disparity axis at fb/(4 z_p)."""
    d = fb.reshape(-1, 1) / (4.0 * planes.reshape(1, -1))          # [N, P]
    i0 = torch.floor(d)
    w1 = d - i0
    ar = torch.arange(ndisp, dtype=fb.dtype, device=fb.device).reshape(1, 1, -1)
    m0 = (ar == i0.unsqueeze(-1)).to(fb.dtype) * (1.0 - w1).unsqueeze(-1)
    m1 = (ar == (i0 + 1.0).unsqueeze(-1)).to(fb.dtype) * w1.unsqueeze(-1)
    return m0 + m1


class SDN(nn.Module):
    def __init__(self, maxdisp: int = 192, n_planes: int = 40, z_min: float = 2.0, z_max: float = 80.0,
                 n_out: int = 80, out_min: float = 1.0, out_max: float = 80.0, tail: str = "full"):
        super().__init__()
        self.psm = PSMNet(maxdisp)
        self.ndisp = maxdisp // 4
        self.register_buffer("planes", torch.linspace(z_min, z_max, n_planes), persistent=False)
        self.register_buffer("out_depths", torch.linspace(out_min, out_max, n_out), persistent=False)
        self.n_out = n_out

    def depth_volume(self, ref, tgt, fb):
        vol = build_cost_volume(ref, tgt, self.ndisp)                 # [N, 2C, D, h, w]
        n, c, d, h, w = vol.shape
        m = interp_matrix(fb, self.planes, d).unsqueeze(1)            # [N, 1, P, D]
        out = torch.matmul(m, vol.reshape(n, c, d, h * w))            # [N, 2C, P, h*w]
        return out.reshape(n, c, -1, h, w)

    def regress(self, cost, h, w):
        c = F.interpolate(cost, size=(self.n_out, h, w), mode="trilinear", align_corners=True).squeeze(1)
        p = F.softmax(c, dim=1)
        return (p * self.out_depths.reshape(1, -1, 1, 1)).sum(1)

    def forward(self, left, right, fb):
        """left/right: normalised float images; fb [N]. Returns depth [N,H,W] (training: 3 outputs)."""
        psm = self.psm
        h, w = left.shape[2], left.shape[3]
        ref = psm.feature_extraction(left)
        tgt = psm.feature_extraction(right)
        cost = self.depth_volume(ref, tgt, fb)
        cost0 = psm.dres0(cost)
        cost0 = psm.dres1(cost0) + cost0
        out1, pre1, post1 = psm.dres2(cost0, None, None)
        out1 = out1 + cost0
        out2, pre2, post2 = psm.dres3(out1, pre1, post1)
        out2 = out2 + cost0
        out3, pre3, post3 = psm.dres4(out2, pre1, post2)
        out3 = out3 + cost0
        cost1 = psm.classif1(out1)
        cost2 = psm.classif2(out2) + cost1
        cost3 = psm.classif3(out3) + cost2
        if self.training:
            return self.regress(cost1, h, w), self.regress(cost2, h, w), self.regress(cost3, h, w)
        return self.regress(cost3, h, w)

    def contract_wrapper(self, depth_min: float, depth_max: float):
        return SDNDepth(self, depth_min, depth_max)


class SDNDepth(nn.Module):
    """plpp contract: uint8 left/right [N,3,H,W], fb [N] -> depth [N,H,W] (m), disparity [N,H,W] (px)."""

    def __init__(self, net: SDN, depth_min: float, depth_max: float, pad_rgb=(124, 116, 104)):
        super().__init__()
        self.norm = Normalize(pad_rgb)
        self.net = net
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)

    def forward(self, left, right, fb):
        depth = self.net(self.norm(left), self.norm(right), fb)
        depth = torch.clamp(depth, self.depth_min, self.depth_max)
        disp = fb.reshape(-1, 1, 1) / depth
        return depth, disp
