"""PSMNet's 3D part rewritten onto ONNX Runtime's fast 2D convolutions (eval only).

ONNX Runtime's CPU Conv3d goes through a generic im2col + SGEMM path, while its
2D Conv has blocked NCHWc kernels (~2x the throughput here). A 3x3x3 stride-1
Conv3d over [N, C, D, H, W] is computed exactly as three 2D convolutions on
the *D-interleaved* layout

    X[n, c, h, w * Q + d] = x[n, c, d, h, w]   (Q = D + 1; column w*Q + D is 0)

one per kd, each a 3x3 kernel over (h, w) with dilation (1, Q) and the input
shifted by kd - 1 columns (asymmetric zero padding), summed. The zero column
after every group of D disparities is the zero padding along D (it separates
w from w + 1), so after every convolution the output is multiplied by a 0/1
column mask. Dilation Q = D + 1 is a constant (D = maxdisp / 4 / 2^k), so H and
W stay dynamic.

BatchNorm (eval) is folded into the weights. The two stride-2 Conv3d of each
hourglass (conv1, conv3; ~8% of the 3D FLOPs) run as the original operator on
the [N, C, D, H, W] view (permute in and out). The ConvTranspose3d (conv5,
conv6) are sub-pixel 2D convolutions on the interleaved layout
(:class:`DIConvTranspose3d`). The cost volume is built directly in the
interleaved layout as its two halves; the first convolution is split along its
input channels instead of concatenating them. The final 32->1 classifier
convolutions of the three branches are linear, so cost3 = c1(a1) + c2(a2) +
c3(a3) is one convolution over the 96 concatenated channels, with its three kd
taps as three output channels and a shift-sum of the 1-channel planes.

Tail (``tail="full"`` only): the same trilinear upsampling to [N, 192, H, W];
the soft-argmin is computed as sum(e * d) / sum(e) with e = exp(c - max_d c)
(ONNX Runtime's Softmax on axis 1 transposes internally and was ~19% of the
run), mathematically identical to softmax followed by the weighted sum.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .psmnet import PSMNet, full_tail_cost


def fold_bn(conv: nn.Module, bn: nn.Module | None):
    """Weights and bias of conv followed by bn (eval). Works for Conv3d (weight
    [Cout, Cin, ...]) and ConvTranspose3d (weight [Cin, Cout, ...])."""
    w = conv.weight.detach().clone()
    transposed = isinstance(conv, nn.ConvTranspose3d)
    cout = w.shape[1] if transposed else w.shape[0]
    b = conv.bias.detach().clone() if conv.bias is not None else torch.zeros(cout)
    if bn is not None:
        s = (bn.weight / torch.sqrt(bn.running_var + bn.eps)).detach()
        shape = [1, cout] + [1] * (w.dim() - 2) if transposed else [cout] + [1] * (w.dim() - 1)
        w = w * s.reshape(shape)
        b = (b - bn.running_mean.detach()) * s + bn.bias.detach()
    return w, b


def to_di(x):
    """[N, C, D, H, W] -> D-interleaved [N, C, H, W * (D + 1)] with zero separators."""
    n, c, d, h, w = x.shape
    y = F.pad(x.permute(0, 1, 3, 4, 2), (0, 1))                      # [N, C, H, W, D+1]
    return y.reshape(n, c, h, w * (d + 1))


def from_di(x, d: int):
    """D-interleaved [N, C, H, W * (d + 1)] -> [N, C, d, H, W]."""
    n, c, h, wq = x.shape
    return x.reshape(n, c, h, -1, d + 1)[..., :d].permute(0, 1, 4, 2, 3)


def di_mask(x, q: int):
    """[1, 1, 1, Wq] float mask: 0 at the separator columns (index % q == q - 1)."""
    cols = torch.arange(x.shape[3], device=x.device)
    return (torch.remainder(cols, q) != q - 1).to(x.dtype).reshape(1, 1, 1, -1)


class _PadConv2d(torch.autograd.Function):
    """conv2d of x zero-padded by pads = (top, left, bottom, right), dilation (1, q):
    exported as ONE ONNX Conv with asymmetric ``pads`` (a separate Pad node would
    stop ONNX Runtime from sharing the NCHWc-reordered input between convs)."""

    @staticmethod
    def forward(ctx, x, w, pads, q, b=None):
        t, l, btm, r = pads
        return F.conv2d(F.pad(x, (l, r, t, btm)), w, b, dilation=(1, q))

    @staticmethod
    def symbolic(g, x, w, pads, q, b=None):
        k = [int(w.type().sizes()[2]), int(w.type().sizes()[3])]
        ins = [x, w] if b is None else [x, w, b]
        return g.op("Conv", *ins, kernel_shape_i=k, pads_i=list(pads), dilations_i=[1, q], strides_i=[1, 1])


class DIConv3d(nn.Module):
    """Conv3d(k=3, stride 1, pad 1) + folded BN on the D-interleaved layout with
    Q = d + 1 (output NOT masked: the caller multiplies by di_mask)."""

    def __init__(self, weight, bias, d: int):
        super().__init__()
        self.q = d + 1
        for kd in range(3):
            self.register_buffer(f"w{kd}", weight[:, :, kd].contiguous().clone())
        self.register_buffer("b", bias.clone())

    def forward(self, x):
        q = self.q
        y = _PadConv2d.apply(x, self.w0, (1, q + 1, 1, q - 1), q)               # x[d - 1]
        y = y + _PadConv2d.apply(x, self.w1, (1, q, 1, q), q, self.b)            # x[d]
        y = y + _PadConv2d.apply(x, self.w2, (1, q - 1, 1, q + 1), q)           # x[d + 1]
        return y


class DIConvTranspose3d(nn.Module):
    """ConvTranspose3d(k=3, stride 2, pad 1, output_padding 1) + folded BN from the
    D-interleaved layout with Q = d + 1 to the one with Q = 2d + 1, as sub-pixel
    convolutions. Per axis: y[2j] = w1 x[j], y[2j+1] = w2 x[j] + w0 x[j+1]; along D
    the odd outputs are anchored at k = j + 1 (y[2k-1] = w2 x[k-1] + w0 x[k]) so
    the D shifts are 0 and -1 column (non-negative pads); the anchor k = d is the
    separator column. Along H and W the four (ph, pw) phases are the output
    channel groups of 2x2 kernels (H offsets 0/+1, W offsets 0/+Q). Three convs:
    even D phase (shift 0), odd D phase (shifts -1 and 0)."""

    def __init__(self, deconv: nn.ConvTranspose3d, bn, d: int):
        super().__init__()
        wt, b = fold_bn(deconv, bn)                                           # [Cin, Cout, 3, 3, 3]
        cin, cout = wt.shape[0], wt.shape[1]
        self.d, self.q, self.cout = d, d + 1, cout
        taps = {0: (1, None), 1: (2, 0)}                                      # phase -> tap at offset 0, +1

        def weight(td):
            k = torch.zeros(2, 2, cout, cin, 2, 2)
            for ph in (0, 1):
                for pw in (0, 1):
                    for oh in (0, 1):
                        for ow in (0, 1):
                            th, tw = taps[ph][oh], taps[pw][ow]
                            if th is None or tw is None:
                                continue
                            k[ph, pw, :, :, oh, ow] = wt[:, :, td, th, tw].t()
            return k.reshape(4 * cout, cin, 2, 2).contiguous()
        self.register_buffer("we", weight(1))                                 # even D phase, shift 0
        self.register_buffer("wo_m1", weight(2))                              # odd D phase, shift -1
        self.register_buffer("wo_0", weight(0))                               # odd D phase, shift 0
        self.register_buffer("b", b.repeat(4))

    def forward(self, x):
        q, d, co = self.q, self.d, self.cout
        ze = _PadConv2d.apply(x, self.we, (0, 0, 1, q), q, self.b)
        zo = _PadConv2d.apply(x, self.wo_m1, (0, 1, 1, q - 1), q) + _PadConv2d.apply(x, self.wo_0, (0, 0, 1, q), q, self.b)
        n, _, h, wq = x.shape
        ze = ze.reshape(n, 2, 2, co, h, -1, q)[..., :d]
        zo = zo.reshape(n, 2, 2, co, h, -1, q)[..., 1:]
        z = torch.stack((ze, zo), -1)                                         # [N, ph, pw, Co, h, w, d, pd]
        z = z.permute(0, 3, 4, 1, 5, 2, 6, 7).reshape(n, co, 2 * h, -1, 2 * d)
        return F.pad(z, (0, 1)).reshape(n, co, 2 * h, -1)


def _di(seq_conv_bn, d):
    return DIConv3d(*fold_bn(seq_conv_bn[0], seq_conv_bn[1]), d)


class FoldedConv3d(nn.Module):
    """Original Conv3d / ConvTranspose3d operator with BN folded (NCDHW)."""

    def __init__(self, conv, bn):
        super().__init__()
        w, b = fold_bn(conv, bn)
        self.transposed = isinstance(conv, nn.ConvTranspose3d)
        self.stride, self.padding = conv.stride, conv.padding
        self.output_padding = getattr(conv, "output_padding", 0)
        self.register_buffer("w", w)
        self.register_buffer("b", b)

    def forward(self, x):
        if self.transposed:
            return F.conv_transpose3d(x, self.w, self.b, stride=self.stride, padding=self.padding,
                                      output_padding=self.output_padding)
        return F.conv3d(x, self.w, self.b, stride=self.stride, padding=self.padding)


class DIHourglass(nn.Module):
    def __init__(self, hg, d: int):
        super().__init__()
        self.d = d
        self.conv1 = FoldedConv3d(hg.conv1[0][0], hg.conv1[0][1])           # stride 2
        self.conv2 = _di(hg.conv2, d // 2)
        self.conv3 = FoldedConv3d(hg.conv3[0][0], hg.conv3[0][1])           # stride 2
        self.conv4 = _di(hg.conv4[0], d // 4)
        self.conv5 = DIConvTranspose3d(hg.conv5[0], hg.conv5[1], d // 4)
        self.conv6 = DIConvTranspose3d(hg.conv6[0], hg.conv6[1], d // 2)

    def forward(self, x, presqu, postsqu):
        d = self.d
        out = to_di(F.relu(self.conv1(from_di(x, d))))                      # [N, 2C, H/2, W/2 * (d/2 + 1)]
        m1 = di_mask(out, d // 2 + 1)
        pre = self.conv2(out) * m1
        pre = F.relu(pre + postsqu) if postsqu is not None else F.relu(pre)
        out = to_di(F.relu(self.conv3(from_di(pre, d // 2))))
        out = F.relu(self.conv4(out)) * di_mask(out, d // 4 + 1)
        c5 = self.conv5(out)
        post = F.relu(c5 + presqu) if presqu is not None else F.relu(c5 + pre)
        out = self.conv6(post)
        return out, pre, post


def build_cost_volume_di(ref, tgt, ndisp: int):
    """The two halves (reference, shifted target) of PSMNet's concatenation cost
    volume directly in the D-interleaved layout [N, C, H, W * (ndisp + 1)]
    (separator columns zero). Not concatenated: the first convolution is split
    along its input channels instead (saves a 2x186 MB copy)."""
    n, c, h, w = ref.shape
    q = ndisp + 1
    xs = torch.arange(w, device=ref.device)
    ds = torch.arange(q, device=ref.device)
    src = xs.unsqueeze(1) - ds.unsqueeze(0)                                  # [W, Q]
    valid = ((src >= 0) & (ds.unsqueeze(0) < ndisp)).to(ref.dtype)          # [W, Q]
    idx = src.clamp(min=0).reshape(-1)
    t = torch.index_select(tgt, 3, idx).reshape(n, c, h, w, q) * valid
    r = ref.unsqueeze(4) * valid
    return r.reshape(n, c, h, w * q), t.reshape(n, c, h, w * q)


class PSMNetConv2d(nn.Module):
    """Eval-only PSMNet with the 3D convolutions as 2D convolutions (see module doc).
    Built from a loaded :class:`PSMNet`; same inputs and output (disparity [N, H, W])."""

    def __init__(self, net: PSMNet):
        super().__init__()
        assert net.tail == "full", "the conv2d rewrite implements the full tail only"
        self.maxdisp = net.maxdisp
        self.disp_grid = net.disp_grid
        d = net.maxdisp // 4
        self.d = d
        self.feature_extraction = net.feature_extraction
        w0, b0 = fold_bn(net.dres0[0][0], net.dres0[0][1])
        c = w0.shape[1] // 2
        self.dres0_0r = DIConv3d(w0[:, :c], b0, d)                            # reference half of the volume
        self.dres0_0t = DIConv3d(w0[:, c:], torch.zeros_like(b0), d)          # target half
        self.dres0_1 = _di(net.dres0[2], d)
        self.dres1_0 = _di(net.dres1[0], d)
        self.dres1_1 = _di(net.dres1[2], d)
        self.dres2 = DIHourglass(net.dres2, d)
        self.dres3 = DIHourglass(net.dres3, d)
        self.dres4 = DIHourglass(net.dres4, d)
        self.classif = nn.ModuleList([_di(c[0], d) for c in (net.classif1, net.classif2, net.classif3)])
        wl = torch.cat([c[2].weight.detach() for c in (net.classif1, net.classif2, net.classif3)], 1)
        self.register_buffer("wlast", wl[0].permute(1, 0, 2, 3).contiguous())  # [3 (kd), 96, 3, 3]

    def cost3(self, left, right):
        d = self.d
        n = left.shape[0]
        feats = self.feature_extraction(torch.cat((left, right), 0))
        ref, tgt = feats[:n], feats[n:]
        vr, vt = build_cost_volume_di(ref, tgt, d)
        m0 = di_mask(vr, d + 1)
        cost0 = F.relu(self.dres0_0r(vr) + self.dres0_0t(vt)) * m0
        cost0 = F.relu(self.dres0_1(cost0)) * m0
        c = F.relu(self.dres1_0(cost0)) * m0
        cost0 = self.dres1_1(c) * m0 + cost0
        out1, pre1, post1 = self.dres2(cost0, None, None)
        out1 = out1 + cost0
        out2, pre2, post2 = self.dres3(out1, pre1, post1)
        out2 = out2 + cost0
        out3, pre3, post3 = self.dres4(out2, pre1, post2)
        out3 = out3 + cost0
        a = torch.cat([F.relu(cl(o)) * m0 for cl, o in zip(self.classif, (out1, out2, out3))], 1)
        # 96 -> 1 conv: the three kd taps as 3 output channels of one conv, then
        # cost[c] = y0[c - 1] + y1[c] + y2[c + 1] on the 1-channel planes
        q = d + 1
        y = _PadConv2d.apply(a, self.wlast, (1, q, 1, q), q)
        y0 = F.pad(y[:, 0:1], (1, 0))[..., :-1]
        y2 = F.pad(y[:, 2:3], (0, 1))[..., 1:]
        return from_di(y0 + y[:, 1:2] + y2, d)                               # [N, 1, D, H, W]

    def forward(self, left, right):
        h, w = left.shape[2], left.shape[3]
        cost = self.cost3(left, right)
        c = full_tail_cost(cost, self.maxdisp, h, w, self.disp_grid)
        e = torch.exp(c - c.amax(1, keepdim=True))
        # a constant plane count where it is maxdisp keeps maxdisp-192 exports byte-identical to before
        n = self.maxdisp if (self.disp_grid == "own" or self.maxdisp == 192) else c.shape[1]
        dv = torch.arange(n, dtype=c.dtype, device=c.device).reshape(1, -1, 1, 1)
        return (e * dv).sum(1) / e.sum(1)
