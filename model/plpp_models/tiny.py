"""A tiny random-weight stereo net with the plpp contract, for tests.

Not a real stereo matcher: disparity = 1 + (maxdisp-1) * sigmoid(f(left,right))
from two small convolutions at 1/4 resolution, bilinearly upsampled. Always
positive and finite, so depth = fb / disp lies in [fb/maxdisp, fb].
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


class TinyStereo(nn.Module):
    def __init__(self, maxdisp: int = 192, seed: int = 0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.maxdisp = maxdisp
        self.conv1 = nn.Conv2d(6, 8, 3, padding=1)
        self.conv2 = nn.Conv2d(8, 1, 3, padding=1)
        with torch.no_grad():
            for p in self.parameters():
                p.copy_(torch.randn(p.shape, generator=g) * 0.1)

    def forward(self, left, right):
        h, w = left.shape[2], left.shape[3]
        x = torch.cat((F.avg_pool2d(left, 4), F.avg_pool2d(right, 4)), 1)
        x = self.conv2(F.relu(self.conv1(x)))
        disp = 1.0 + (self.maxdisp - 1.0) * torch.sigmoid(x)
        disp = F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=True)
        return disp.squeeze(1)
