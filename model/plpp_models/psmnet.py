"""PSMNet (stacked hourglass), after JiaRenChang/PSMNet models/stackhourglass.py.

Parameter names match the official code exactly so that the official
checkpoints load with ``strict=True``. Changes made for export (the maths is
unchanged):

* the cost volume is built without a Python loop over disparities
  (one Gather with a shift index, then a mask for x < d);
* no ``.cuda()``; every upsampling uses ``align_corners=True`` (the official
  code used ``F.upsample`` of PyTorch 0.4, whose behaviour that is; with
  ``align_corners=False`` the KITTI weights give a ~1.5 px disparity bias);
* :class:`StereoDepth` wraps the network with the plpp contract: uint8 RGB in,
  ImageNet normalisation in the graph, ``depth = fb / max(disp, eps)`` out.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def convbn(in_planes, out_planes, kernel_size, stride, pad, dilation):
    return nn.Sequential(
        nn.Conv2d(in_planes, out_planes, kernel_size=kernel_size, stride=stride,
                  padding=dilation if dilation > 1 else pad, dilation=dilation, bias=False),
        nn.BatchNorm2d(out_planes))


def convbn_3d(in_planes, out_planes, kernel_size, stride, pad):
    return nn.Sequential(
        nn.Conv3d(in_planes, out_planes, kernel_size=kernel_size, padding=pad, stride=stride, bias=False),
        nn.BatchNorm3d(out_planes))


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes, planes, stride, downsample, pad, dilation):
        super().__init__()
        self.conv1 = nn.Sequential(convbn(inplanes, planes, 3, stride, pad, dilation), nn.ReLU(inplace=True))
        self.conv2 = convbn(planes, planes, 3, 1, pad, dilation)
        self.downsample = downsample
        self.stride = stride

    def forward(self, x):
        out = self.conv2(self.conv1(x))
        if self.downsample is not None:
            x = self.downsample(x)
        return out + x


def _up2d(x, like):
    return F.interpolate(x, size=(like.shape[2], like.shape[3]), mode="bilinear", align_corners=True)


class FeatureExtraction(nn.Module):
    def __init__(self):
        super().__init__()
        self.inplanes = 32
        self.firstconv = nn.Sequential(
            convbn(3, 32, 3, 2, 1, 1), nn.ReLU(inplace=True),
            convbn(32, 32, 3, 1, 1, 1), nn.ReLU(inplace=True),
            convbn(32, 32, 3, 1, 1, 1), nn.ReLU(inplace=True))
        self.layer1 = self._make_layer(BasicBlock, 32, 3, 1, 1, 1)
        self.layer2 = self._make_layer(BasicBlock, 64, 16, 2, 1, 1)
        self.layer3 = self._make_layer(BasicBlock, 128, 3, 1, 1, 1)
        self.layer4 = self._make_layer(BasicBlock, 128, 3, 1, 1, 2)
        self.branch1 = nn.Sequential(nn.AvgPool2d((64, 64), stride=(64, 64)), convbn(128, 32, 1, 1, 0, 1), nn.ReLU(inplace=True))
        self.branch2 = nn.Sequential(nn.AvgPool2d((32, 32), stride=(32, 32)), convbn(128, 32, 1, 1, 0, 1), nn.ReLU(inplace=True))
        self.branch3 = nn.Sequential(nn.AvgPool2d((16, 16), stride=(16, 16)), convbn(128, 32, 1, 1, 0, 1), nn.ReLU(inplace=True))
        self.branch4 = nn.Sequential(nn.AvgPool2d((8, 8), stride=(8, 8)), convbn(128, 32, 1, 1, 0, 1), nn.ReLU(inplace=True))
        self.lastconv = nn.Sequential(
            convbn(320, 128, 3, 1, 1, 1), nn.ReLU(inplace=True),
            nn.Conv2d(128, 32, kernel_size=1, padding=0, stride=1, bias=False))

    def _make_layer(self, block, planes, blocks, stride, pad, dilation):
        downsample = None
        if stride != 1 or self.inplanes != planes * block.expansion:
            downsample = nn.Sequential(
                nn.Conv2d(self.inplanes, planes * block.expansion, kernel_size=1, stride=stride, bias=False),
                nn.BatchNorm2d(planes * block.expansion))
        layers = [block(self.inplanes, planes, stride, downsample, pad, dilation)]
        self.inplanes = planes * block.expansion
        for _ in range(1, blocks):
            layers.append(block(self.inplanes, planes, 1, None, pad, dilation))
        return nn.Sequential(*layers)

    def forward(self, x):
        output = self.firstconv(x)
        output = self.layer1(output)
        output_raw = self.layer2(output)
        output = self.layer3(output_raw)
        output_skip = self.layer4(output)
        b1 = _up2d(self.branch1(output_skip), output_skip)
        b2 = _up2d(self.branch2(output_skip), output_skip)
        b3 = _up2d(self.branch3(output_skip), output_skip)
        b4 = _up2d(self.branch4(output_skip), output_skip)
        feat = torch.cat((output_raw, output_skip, b4, b3, b2, b1), 1)
        return self.lastconv(feat)


class Hourglass(nn.Module):
    def __init__(self, inplanes):
        super().__init__()
        self.conv1 = nn.Sequential(convbn_3d(inplanes, inplanes * 2, 3, 2, 1), nn.ReLU(inplace=True))
        self.conv2 = convbn_3d(inplanes * 2, inplanes * 2, 3, 1, 1)
        self.conv3 = nn.Sequential(convbn_3d(inplanes * 2, inplanes * 2, 3, 2, 1), nn.ReLU(inplace=True))
        self.conv4 = nn.Sequential(convbn_3d(inplanes * 2, inplanes * 2, 3, 1, 1), nn.ReLU(inplace=True))
        self.conv5 = nn.Sequential(
            nn.ConvTranspose3d(inplanes * 2, inplanes * 2, kernel_size=3, padding=1, output_padding=1, stride=2, bias=False),
            nn.BatchNorm3d(inplanes * 2))
        self.conv6 = nn.Sequential(
            nn.ConvTranspose3d(inplanes * 2, inplanes, kernel_size=3, padding=1, output_padding=1, stride=2, bias=False),
            nn.BatchNorm3d(inplanes))

    def forward(self, x, presqu, postsqu):
        out = self.conv1(x)
        pre = self.conv2(out)
        pre = F.relu(pre + postsqu) if postsqu is not None else F.relu(pre)
        out = self.conv3(pre)
        out = self.conv4(out)
        post = F.relu(self.conv5(out) + presqu) if presqu is not None else F.relu(self.conv5(out) + pre)
        out = self.conv6(post)
        return out, pre, post


def build_cost_volume(ref, tgt, ndisp: int):
    """Concatenation cost volume [N, 2C, D, H, W] of the official code.

    cost[:, :C, d, :, x] = ref[..., x] and cost[:, C:, d, :, x] = tgt[..., x-d]
    for x >= d, zero for x < d. Built with one gather, no Python loop.
    """
    n, c, h, w = ref.shape
    xs = torch.arange(w, device=ref.device)
    ds = torch.arange(ndisp, device=ref.device)
    src = xs.unsqueeze(0) - ds.unsqueeze(1)              # [D, W]
    valid = (src >= 0).to(ref.dtype)                      # [D, W]
    idx = src.clamp(min=0).reshape(-1)                    # [D*W]
    t = torch.index_select(tgt, 3, idx).reshape(n, c, h, ndisp, w)
    r = ref.unsqueeze(3)                                  # [N, C, H, 1, W]
    vol = torch.cat((r * valid, t * valid), 1)            # [N, 2C, H, D, W]
    return vol.permute(0, 1, 3, 2, 4)                     # [N, 2C, D, H, W]


OFFICIAL_MAXDISP = 192


def disparity_grid_matrix(nplanes: int, device=None, dtype=torch.float32):
    """[n_out, nplanes] linear interpolation along disparity that keeps the quarter ->
    full-resolution disparity mapping of the official maxdisp 192 model
    (align_corners=True from 48 to 192 planes: quarter plane k <-> disparity
    k * 191 / 47) for a cost volume with fewer quarter planes. Output planes are
    the disparities 0 .. n_out - 1 that lie inside the volume (no extrapolation):
    n_out = floor((nplanes - 1) * 191 / 47) + 1 (143 for 36 planes, 126 for 32)."""
    q = OFFICIAL_MAXDISP // 4
    ratio = (q - 1) / (OFFICIAL_MAXDISP - 1)
    n_out = int(((nplanes - 1) * (OFFICIAL_MAXDISP - 1)) // (q - 1)) + 1
    pos = torch.arange(n_out, dtype=torch.float64) * ratio
    i0 = pos.floor().long().clamp(max=nplanes - 1)
    f = pos - i0
    m = torch.zeros(n_out, nplanes, dtype=torch.float64)
    m[torch.arange(n_out), i0] += 1 - f
    i1 = (i0 + 1).clamp(max=nplanes - 1)
    m[torch.arange(n_out), i1] += f
    return m.to(device=device, dtype=dtype)


def full_tail_cost(cost, maxdisp: int, h: int, w: int, grid: str):
    """Cost [N, 1, D, H/4, W/4] -> full-resolution cost [N, P, H, W] over disparities 0..P-1.

    grid="own": the official tail, trilinear (align_corners=True) to maxdisp planes
    (P = maxdisp). grid="192": for maxdisp < 192, the same spatial bilinear
    upsampling but the disparity axis interpolated on the official 192 model's
    grid (:func:`disparity_grid_matrix`; P = 143 at maxdisp 144). For maxdisp 192
    both are the official tail."""
    if grid == "own" or maxdisp == OFFICIAL_MAXDISP:
        return F.interpolate(cost, size=(maxdisp, h, w), mode="trilinear", align_corners=True).squeeze(1)
    n, _, d = cost.shape[:3]
    c = F.interpolate(cost.squeeze(1), size=(h, w), mode="bilinear", align_corners=True)   # [N, D, H, W]
    m = disparity_grid_matrix(d, cost.device, cost.dtype)
    return torch.matmul(m, c.reshape(n, d, h * w)).reshape(n, m.shape[0], h, w)


class PSMNet(nn.Module):
    """Stacked-hourglass PSMNet. ``forward`` returns disparity [N, H, W] in
    input pixels (eval: the third output; training: the three outputs).

    tail="full": official tail (trilinear upsampling of the cost to
    [maxdisp, H, W], softmax, soft-argmin at full resolution).
    tail="quarter": softmax and soft-argmin at 1/4 resolution over maxdisp/4
    planes, disparity x4 then bilinear x4 upsampling (cheaper; measured much
    less accurate with the KITTI weights, see model/README.md).
    tail="q192": cost upsampled along disparity only (maxdisp planes) at 1/4
    spatial resolution, softmax + soft-argmin there, then bilinear x4
    upsampling of the disparity (the spatial interpolation moves after the
    softmax; 16x less tail work).
    """

    def __init__(self, maxdisp: int = 192, tail: str = "full", disp_grid: str = "192"):
        super().__init__()
        self.maxdisp = maxdisp
        self.tail = tail
        self.disp_grid = disp_grid
        self.feature_extraction = FeatureExtraction()
        self.dres0 = nn.Sequential(convbn_3d(64, 32, 3, 1, 1), nn.ReLU(inplace=True),
                                   convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True))
        self.dres1 = nn.Sequential(convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True),
                                   convbn_3d(32, 32, 3, 1, 1))
        self.dres2 = Hourglass(32)
        self.dres3 = Hourglass(32)
        self.dres4 = Hourglass(32)
        self.classif1 = nn.Sequential(convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True),
                                      nn.Conv3d(32, 1, kernel_size=3, padding=1, stride=1, bias=False))
        self.classif2 = nn.Sequential(convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True),
                                      nn.Conv3d(32, 1, kernel_size=3, padding=1, stride=1, bias=False))
        self.classif3 = nn.Sequential(convbn_3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True),
                                      nn.Conv3d(32, 1, kernel_size=3, padding=1, stride=1, bias=False))

    def cost_outputs(self, left, right):
        """The three cost volumes [N, 1, D/4, H/4, W/4] (before upsampling)."""
        ref = self.feature_extraction(left)
        tgt = self.feature_extraction(right)
        cost = build_cost_volume(ref, tgt, self.maxdisp // 4)
        cost0 = self.dres0(cost)
        cost0 = self.dres1(cost0) + cost0
        out1, pre1, post1 = self.dres2(cost0, None, None)
        out1 = out1 + cost0
        out2, pre2, post2 = self.dres3(out1, pre1, post1)
        out2 = out2 + cost0
        out3, pre3, post3 = self.dres4(out2, pre1, post2)
        out3 = out3 + cost0
        cost1 = self.classif1(out1)
        cost2 = self.classif2(out2) + cost1
        cost3 = self.classif3(out3) + cost2
        return cost1, cost2, cost3

    def regress(self, cost, h, w):
        if self.tail == "q192":
            c = F.interpolate(cost, size=(self.maxdisp, cost.shape[3], cost.shape[4]), mode="trilinear",
                              align_corners=True).squeeze(1)                # [N, maxdisp, H/4, W/4]
            p = F.softmax(c, dim=1)
            d = torch.arange(self.maxdisp, dtype=c.dtype, device=c.device).reshape(1, -1, 1, 1)
            disp = (p * d).sum(1, keepdim=True)
            disp = F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=True)
            return disp.squeeze(1)
        if self.tail == "quarter":
            c = cost.squeeze(1)                                      # [N, D/4, H/4, W/4]
            p = F.softmax(c, dim=1)
            d = torch.arange(c.shape[1], dtype=c.dtype, device=c.device).reshape(1, -1, 1, 1)
            disp = (p * d).sum(1, keepdim=True) * 4.0
            disp = F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=True)
            return disp.squeeze(1)
        c = full_tail_cost(cost, self.maxdisp, h, w, self.disp_grid)
        p = F.softmax(c, dim=1)
        n = self.maxdisp if (self.disp_grid == "own" or self.maxdisp == OFFICIAL_MAXDISP) else c.shape[1]
        d = torch.arange(n, dtype=c.dtype, device=c.device).reshape(1, -1, 1, 1)
        return (p * d).sum(1)

    def forward(self, left, right):
        h, w = left.shape[2], left.shape[3]
        cost1, cost2, cost3 = self.cost_outputs(left, right)
        if self.training:
            return self.regress(cost1, h, w), self.regress(cost2, h, w), self.regress(cost3, h, w)
        return self.regress(cost3, h, w)


class Normalize(nn.Module):
    """uint8 RGB [N,3,H,W] -> ImageNet-normalised float32 (RGB/255 - mean) / std.

    Pixels whose colour is exactly ``pad_rgb`` are padding: they become exactly
    0 (PSMNet's KITTI script pads the normalised image with zeros). The pad
    colour is the ImageNet mean rounded, so a real pixel of that colour changes
    by less than one grey level (0.006 in normalised units).
    """

    def __init__(self, pad_rgb=(124, 116, 104)):
        super().__init__()
        mean = torch.tensor(IMAGENET_MEAN).reshape(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD).reshape(1, 3, 1, 1)
        self.register_buffer("mean", mean, persistent=False)
        self.register_buffer("std", std, persistent=False)
        self.pad_rgb = pad_rgb
        if pad_rgb is not None:
            self.register_buffer("pad", torch.tensor(pad_rgb, dtype=torch.float32).reshape(1, 3, 1, 1),
                                 persistent=False)

    def forward(self, x):
        xf = x.to(torch.float32)
        out = (xf / 255.0 - self.mean) / self.std
        if self.pad_rgb is not None:
            valid = (torch.abs(xf - self.pad).sum(1, keepdim=True) > 0).to(torch.float32)
            out = out * valid
        return out


class StereoDepth(nn.Module):
    """plpp model contract around a disparity network.

    inputs  left, right: uint8 [N,3,H,W] RGB; fb: float32 [N] (focal x baseline, px*m)
    outputs depth: float32 [N,H,W] = clamp(fb / max(disp, eps), depth_min, depth_max),
            disparity: float32 [N,H,W] (pixels at the input resolution)
    """

    def __init__(self, net: nn.Module, depth_min: float, depth_max: float, eps: float = 1e-3,
                 pad_rgb=(124, 116, 104)):
        super().__init__()
        self.norm = Normalize(pad_rgb)
        self.net = net
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)
        self.eps = float(eps)

    def forward(self, left, right, fb):
        disp = self.net(self.norm(left), self.norm(right))
        depth = fb.reshape(-1, 1, 1) / torch.clamp(disp, min=self.eps)
        depth = torch.clamp(depth, self.depth_min, self.depth_max)
        return depth, disp


class SubpixelDeconvBN(nn.Module):
    """ConvTranspose3d(k=3, s=2, p=1, output_padding=1) + BatchNorm3d (eval) as
    one Conv3d(k=2) with 8x output channels on the input padded by one voxel at
    the far end of each axis, followed by a 3D pixel shuffle. Exact in eval mode;
    exists because ONNX Runtime quantises Conv but not 3D ConvTranspose.

    1D: y[2j] = w[1] x[j], y[2j+1] = w[2] x[j] + w[0] x[j+1].
    """

    def __init__(self, deconv: nn.ConvTranspose3d, bn: nn.BatchNorm3d):
        super().__init__()
        W = deconv.weight.detach()                                   # [Cin, Cout, 3, 3, 3]
        cin, cout = W.shape[0], W.shape[1]
        s = (bn.weight / torch.sqrt(bn.running_var + bn.eps)).detach()
        t = (bn.bias - bn.running_mean * s).detach()
        taps = {0: (1, None), 1: (2, 0)}                             # phase -> kernel index at offset 0, +1
        k = torch.zeros(8, cout, cin, 2, 2, 2)
        for pd in (0, 1):
            for ph in (0, 1):
                for pw in (0, 1):
                    ph_i = (pd * 2 + ph) * 2 + pw
                    for od in (0, 1):
                        for oh in (0, 1):
                            for ow in (0, 1):
                                kd, kh, kw = taps[pd][od], taps[ph][oh], taps[pw][ow]
                                if kd is None or kh is None or kw is None:
                                    continue
                                k[ph_i, :, :, od, oh, ow] = W[:, :, kd, kh, kw].t()
        k = k * s.reshape(1, cout, 1, 1, 1, 1)
        self.cout = cout
        self.conv = nn.Conv3d(cin, 8 * cout, kernel_size=2, bias=True)
        with torch.no_grad():
            self.conv.weight.copy_(k.reshape(8 * cout, cin, 2, 2, 2))
            self.conv.bias.copy_(t.repeat(8))

    def forward(self, x):
        n, _, d, h, w = x.shape
        y = self.conv(F.pad(x, (0, 1, 0, 1, 0, 1)))                  # [N, 8*Cout, D, H, W]
        y = y.reshape(n, 2, 2, 2, self.cout, d, h, w)
        y = y.permute(0, 4, 5, 1, 6, 2, 7, 3)                        # [N, Cout, D, 2, H, 2, W, 2]
        return y.reshape(n, self.cout, 2 * d, 2 * h, 2 * w)


def use_subpixel_deconvs(net: nn.Module) -> nn.Module:
    """Replace every hourglass conv5/conv6 (ConvTranspose3d + BN) in place (eval only)."""
    for m in net.modules():
        if isinstance(m, Hourglass):
            for name in ("conv5", "conv6"):
                seq = getattr(m, name)
                if isinstance(seq, nn.Sequential):
                    setattr(m, name, SubpixelDeconvBN(seq[0], seq[1]))
    return net
