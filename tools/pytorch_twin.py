"""PyTorch twin of morefusion-rs's pose networks, for speed comparisons on the same machine.

Same layers and sizes as `NetworkConfig::{paper, small}` in model/src/network.rs (dilated
ResNet-18, adaptive PSP, point encoders, average voxelisation by index_add, occupancy convs,
strided 3D convs, trilinear sampling by grid_sample, heads) and the same ADD + confidence loss on
500 model points. Not used by the Rust code.

    python tools/pytorch_twin.py --preset small --batch 16 --iters 2
    python tools/pytorch_twin.py --preset paper --device cuda   # on a GPU (tools/gpu_run.sh)
"""
import argparse, resource, time
import torch, torch.nn as nn, torch.nn.functional as F

PRESETS = {
    #        resnet widths,        psp bottleneck, up, channels, stages, rgb enc, pcd enc, occ enc, conv3d, heads
    "paper": ([64, 128, 256, 512], 1024, [256, 64, 64], 32, 3, [64, 128], [8, 16], [8, 16], [256, 512], [640, 256, 128], 256, 1000),
    "small": ([32, 64, 128, 256], 256, [64, 32, 32], 32, 2, [64, 128], [8, 16], [8, 16], [64, 128], [256, 128, 64], 128, 500),
    # configs/cpu_small.toml (`morefusion bench-network --config configs/cpu_small.toml`)
    "cpu_small": ([16, 32, 64, 128], 128, [32, 32, 32], 32, 2, [32, 64], [8, 16], [8, 16], [32, 64], [128, 64, 32], 128, 500),
}

AT_POINTS = False

class Block(nn.Module):
    def __init__(s, cin, cout, stride, dil):
        super().__init__()
        s.c1 = nn.Conv2d(cin, cout, 3, stride, dil, dil, bias=False); s.b1 = nn.BatchNorm2d(cout)
        s.c2 = nn.Conv2d(cout, cout, 3, 1, dil, dil, bias=False); s.b2 = nn.BatchNorm2d(cout)
        s.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)) if cin != cout or stride != 1 else None
    def forward(s, x):
        i = s.down(x) if s.down is not None else x
        return F.relu(s.b2(s.c2(F.relu(s.b1(s.c1(x))))) + i)

class Pixel(nn.Module):
    def __init__(s, w, bott, up, ch, stages):
        super().__init__()
        s.stem = nn.Sequential(nn.Conv2d(3, w[0], 7, 2, 3, bias=False), nn.BatchNorm2d(w[0]), nn.ReLU(), nn.MaxPool2d(3, 2, 1))
        s.layers = nn.Sequential(Block(w[0], w[0], 1, 1), Block(w[0], w[0], 1, 1), Block(w[0], w[1], 2, 1), Block(w[1], w[1], 1, 1),
                                 Block(w[1], w[2], 1, 1), Block(w[2], w[2], 1, 2), Block(w[2], w[3], 1, 1), Block(w[3], w[3], 1, 4))
        c = w[3]
        s.levels = nn.ModuleList([nn.Conv2d(c, c, 1, bias=False) for _ in range(4)])
        s.bott = nn.Conv2d(5 * c, bott, 1); s.drop = nn.Dropout(0.3)
        ups, cin = [], bott
        for cout in up[:stages]:
            ups.append(nn.Sequential(nn.Conv2d(cin, cout, 3, 1, 1), nn.PReLU())); cin = cout
        s.ups = nn.ModuleList(ups); s.last = nn.Conv2d(cin, ch, 1)
    def forward(s, rgb, pixels):
        b, _, size, _ = rgb.shape
        x = s.layers(s.stem(rgb)); h, w = x.shape[2:]
        parts = [x] + [F.interpolate(l(F.adaptive_avg_pool2d(x, n)), (h, w), mode="bilinear", align_corners=True) for l, n in zip(s.levels, [1, 2, 3, 6])]
        y = s.drop(F.relu(s.bott(torch.cat(parts, 1))))
        for i, u in enumerate(s.ups):
            if AT_POINTS and i + 1 == len(s.ups):
                return s.last_stage_at_points(u, y, pixels, size)
            y = u(F.interpolate(y, scale_factor=2, mode="bilinear", align_corners=True))
            if i + 1 < len(s.ups): y = F.dropout(y, 0.15, s.training)
        f = F.log_softmax(s.last(y), 1)
        c, hh, ww = f.shape[1:]; r = size // hh
        idx = (pixels // size // r) * ww + (pixels % size) // r
        return f.reshape(b, c, hh * ww).gather(2, idx[:, None, :].expand(b, c, idx.shape[1])).transpose(1, 2)

    def last_stage_at_points(s, u, y, pixels, size):
        # --at-points: the last stage's 3x3 conv, PReLU, 1x1 conv and log-softmax only at the
        # sampled pixels (as morefusion-rs's Psp::forward_at); the upsampling itself stays full.
        U = F.interpolate(y, scale_factor=2, mode="bilinear", align_corners=True)
        b, c, H, W = U.shape; r = size // H
        py, px = pixels // size // r, (pixels % size) // r
        Up = F.pad(U, (1, 1, 1, 1)).reshape(b, c, (H + 2) * (W + 2))
        taps = torch.stack([(py + dy + 1) * (W + 2) + px + dx + 1 for dy in (-1, 0, 1) for dx in (-1, 0, 1)], 2)
        g = Up.gather(2, taps.reshape(b, 1, -1).expand(b, c, -1)).reshape(b, c, -1, 9)
        conv, act = u[0], u[1]
        z = act(torch.einsum("bcpk,ock->bpo", g, conv.weight.reshape(conv.out_channels, c, 9)) + conv.bias)
        return F.log_softmax(z @ s.last.weight.reshape(s.last.out_channels, -1).t() + s.last.bias, -1)

def mlp(ws, relu_last=True):
    layers = []
    for i in range(len(ws) - 1):
        layers.append(nn.Linear(ws[i], ws[i + 1]))
        if i + 2 < len(ws) or relu_last: layers.append(nn.ReLU())
    return nn.Sequential(*layers)

class MoreFusion(nn.Module):
    def __init__(s, p):
        super().__init__()
        w, bott, up, ch, stages, renc, penc, oenc, c3, heads = p[:10]
        s.pixel = Pixel(w, bott, up, ch, stages)
        s.rgb1, s.rgb2 = mlp([ch, renc[0]]), mlp([renc[0], renc[1]])
        s.pcd1, s.pcd2 = mlp([3, penc[0]]), mlp([penc[0], penc[1]])
        s.occ = nn.Sequential(nn.Conv3d(1, oenc[0], 3, 1, 1), nn.ReLU(), nn.Conv3d(oenc[0], oenc[1], 3, 1, 2, 2), nn.ReLU())
        s.conv3 = nn.Conv3d(renc[1] + penc[1] + oenc[1], c3[0], 4, 2, 1); s.conv4 = nn.Conv3d(c3[0], c3[1], 4, 2, 1)
        feat = renc[0] + penc[0] + renc[1] + penc[1] + c3[0] + c3[1]
        s.rot, s.trans, s.conf = (mlp([feat] + heads + [21 * k], False) for k in (4, 3, 1))
    def forward(s, rgb, pixels, points, origin, pitch, cls, occ, D=32):
        b, p, _ = points.shape
        vox = (points - origin[:, None]) / pitch[:, None, None]
        pix = s.pixel(rgb, pixels)
        r1 = s.rgb1(pix); r2 = s.rgb2(r1); g1 = s.pcd1(D / 2 - 0.5 - vox); g2 = s.pcd2(g1)
        f1, f2 = torch.cat([r1, g1], 2), torch.cat([r2, g2], 2)
        idx = (vox + 0.5).floor().long(); inside = ((idx >= 0) & (idx < D)).all(2)
        dev = points.device
        flat = torch.arange(b, device=dev)[:, None] * D ** 3 + (idx[..., 0] * D + idx[..., 1]) * D + idx[..., 2]
        flat = torch.where(inside, flat, torch.full_like(flat, b * D ** 3)).reshape(-1)
        c = f2.shape[2]
        sums = torch.zeros(b * D ** 3 + 1, c, device=dev).index_add(0, flat, f2.reshape(-1, c))
        cnt = torch.zeros(b * D ** 3 + 1, 1, device=dev).index_add(0, flat, torch.ones(b * p, 1, device=dev))
        grid = (sums / cnt.clamp(min=1))[:-1].reshape(b, D, D, D, c).permute(0, 4, 1, 2, 3)
        grid = torch.cat([grid, s.occ(occ)], 1)
        def sample(g, x):  # x in voxel units of g; grid_sample wants (z, y, x) order in [-1, 1]
            n = g.shape[2]; coords = (x / (n - 1)) * 2 - 1
            return F.grid_sample(g, coords.flip(-1)[:, :, None, None, :], align_corners=True).reshape(b, g.shape[1], p).transpose(1, 2)
        h3 = F.relu(s.conv3(grid)); h4 = F.relu(s.conv4(h3))
        feat = torch.cat([f1, f2, sample(h3, vox / 2), sample(h4, vox / 4)], 2)
        def pick(x, k): return x.reshape(b, p, 21, k).gather(2, (cls - 1)[:, None, None, None].expand(b, p, 1, k)).reshape(b, p, k)
        q = pick(s.rot(feat), 4); q = q / (q.norm(dim=2, keepdim=True) + 1e-5)
        t = points + pick(s.trans(feat), 3) * pitch[:, None, None]
        return q, t, torch.sigmoid(pick(s.conf(feat), 1))[..., 0]

def quat_to_mat(q):
    q = q * (2 / (q * q).sum(-1, keepdim=True).clamp(min=1e-12)).sqrt()
    w, x, y, z = q.unbind(-1)
    return torch.stack([1 - (y*y + z*z), x*y - z*w, x*z + y*w, x*y + z*w, 1 - (x*x + z*z), y*z - x*w, x*z - y*w, y*z + x*w, 1 - (x*x + y*y)], -1).reshape(*q.shape[:-1], 3, 3)

def loss_fn(q, t, q_true, t_true, pts):
    pred = pts[:, None] @ quat_to_mat(q).transpose(-1, -2) + t[:, :, None]
    gt = pts @ quat_to_mat(q_true).transpose(-1, -2) + t_true[:, None]
    return pred, ((pred - gt[:, None]).pow(2).sum(-1) + 1e-12).sqrt().mean(-1)

def training_loss(net, inputs, q_true, t_true, model_pts):
    q, t, c = net(*inputs)
    _, d = loss_fn(q, t, q_true, t_true, model_pts)
    return (d * c - 0.015 * c.clamp(min=1e-6).log()).mean()

# Layer groups of the --flops table: module-name prefixes, in the network's order.
FLOP_GROUPS = [("2D: ResNet-18 stem + blocks", ("MoreFusion.pixel.stem", "MoreFusion.pixel.layers")),
               ("2D: PSP pyramid + bottleneck", ("MoreFusion.pixel.levels", "MoreFusion.pixel.bott")),
               ("2D: PSP upsampling stages + last 1x1", ("MoreFusion.pixel.ups", "MoreFusion.pixel.last")),
               ("point encoders (rgb, pcd)", ("MoreFusion.rgb", "MoreFusion.pcd")),
               ("3D: occupancy encoder (32^3)", ("MoreFusion.occ",)),
               ("3D: strided conv3 + conv4", ("MoreFusion.conv3", "MoreFusion.conv4")),
               ("heads (rotation, translation, confidence)", ("MoreFusion.rot", "MoreFusion.trans", "MoreFusion.conf"))]

def count_flops(net, inputs, q_true, t_true, model_pts):
    """FLOPs of one forward and one forward + backward, by layer group; 1 multiply-add = 2 FLOPs.

    torch.utils.flop_counter counts the convolutions and matrix products (forward and their
    gradients; element-wise layers, pooling and sampling are left out: a few percent). Its
    attribution of backward work to modules is unreliable (it counts some twice), so a layer's
    backward is derived from its counted forward: the weight gradient costs what the forward
    costs, the input gradient the same again where the layer's input needs a gradient. The
    derived total is printed beside the counter's own total of the same step."""
    from torch.utils.flop_counter import FlopCounterMode
    leaves = {"MoreFusion." + n: m for n, m in net.named_modules() if n and not list(m.children())}
    needs_input_grad = {}
    hooks = [m.register_forward_hook(lambda m, i, o, n=n: needs_input_grad.__setitem__(n, i[0].requires_grad))
             for n, m in leaves.items()]
    net.train()
    with FlopCounterMode(display=False, depth=None) as fwd_counter:
        loss = training_loss(net, inputs, q_true, t_true, model_pts)
    for h in hooks:
        h.remove()
    with FlopCounterMode(display=False, depth=None) as bwd_counter:
        loss.backward()
    fwd = {k: sum(ops.values()) for k, ops in fwd_counter.get_flop_counts().items() if k in leaves}
    step = {k: v * (2 + needs_input_grad.get(k, True)) for k, v in fwd.items()}
    def group(d, prefixes):
        return sum(v for k, v in d.items() if k.startswith(prefixes)) / 1e9
    fwd_total = fwd_counter.get_total_flops()
    step_total = fwd_total + bwd_counter.get_total_flops()
    print(f"{'layer group':46} {'forward GFLOP':>14} {'fwd+bwd GFLOP':>14}")
    for label, prefixes in FLOP_GROUPS:
        print(f"{label:46} {group(fwd, prefixes):14.2f} {group(step, prefixes):14.2f}")
    rest_fwd = fwd_total / 1e9 - group(fwd, ("MoreFusion.",))
    print(f"{'outside layers (last PSP stage at points, loss)':46} {rest_fwd:14.2f} {3 * rest_fwd:14.2f}")
    derived = group(step, ("MoreFusion.",)) + 3 * rest_fwd
    print(f"{'total (derived)':46} {fwd_total / 1e9:14.2f} {derived:14.2f}")
    print(f"{'total (flop_counter, forward + backward)':46} {fwd_total / 1e9:14.2f} {step_total / 1e9:14.2f}")
    # morefusion-rs's sparse path (model/src/sparse_conv.rs, `sparse_voxels`): conv3's input
    # channels of voxelised point features are convolved only at the occupied voxels, each of which
    # meets 8 of the 4^3 taps at stride 2; its occupancy channels stay dense.
    points, origin, pitch = inputs[2:5]
    vox = ((points - origin[:, None]) / pitch[:, None, None] + 0.5).floor().long()
    occupied = sum(len({tuple(v) for v in sample.tolist()}) for sample in vox)
    c_out, c_in = net.conv3.weight.shape[:2]
    c_occ = net.occ[-2].out_channels
    dense_voxel_part = fwd["MoreFusion.conv3"] * (c_in - c_occ) / c_in
    sparse_voxel_part = 2 * occupied * 8 * (c_in - c_occ) * c_out
    ours = derived - 3 * (dense_voxel_part - sparse_voxel_part) / 1e9
    print(f"{'total as morefusion-rs computes it (sparse conv3)':46} {'':14} {ours:14.2f}"
          f"  ({occupied} occupied voxels in the batch)")
    n = 2048  # a large square product: what this CPU's GEMM reaches at best
    x, y = torch.randn(n, n), torch.randn(n, n)
    x @ y
    t0 = time.time(); reps = 10
    for _ in range(reps):
        x @ y
    print(f"matmul {n}^3 (MKL, {torch.get_num_threads()} threads): {2 * n ** 3 * reps / (time.time() - t0) / 1e9:.0f} GFLOP/s")

def main():
    ap = argparse.ArgumentParser(); ap.add_argument("--preset", default="small"); ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--iters", type=int, default=2)
    ap.add_argument("--at-points", action="store_true", help="last PSP stage only at the sampled pixels")
    ap.add_argument("--device", default="cpu", help="cpu, or cuda on a GPU machine")
    ap.add_argument("--threads", type=int, default=2, help="CPU threads (the 2-core machine's count)")
    ap.add_argument("--flops", action="store_true",
                    help="count each layer's FLOPs (torch.utils.flop_counter: convolutions and matrix products) and exit")
    global AT_POINTS
    a = ap.parse_args(); AT_POINTS = a.at_points
    torch.set_num_threads(a.threads); p = PRESETS[a.preset]; crop, pts = p[10], p[11]; b = a.batch
    dev = torch.device(a.device); cuda = dev.type == "cuda"
    def sync():
        if cuda: torch.cuda.synchronize()
    def memory():
        rss = f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss/1024:.0f} MiB"
        return rss + (f", GPU peak {torch.cuda.max_memory_allocated() / 2**20:.0f} MiB" if cuda else "")
    net = MoreFusion(p)
    rgb = torch.randn(b, 3, crop, crop); pixels = torch.randint(0, crop * crop, (b, pts))
    centre = torch.tensor([0.0, 0.0, 0.6]).repeat(b, 1); pitch = torch.full((b,), 0.006)
    points = centre[:, None] + (torch.rand(b, pts, 3) - 0.5) * 0.1; origin = centre - 15.5 * 0.006
    cls = torch.arange(b) % 21 + 1; occ = (torch.rand(b, 1, 32, 32, 32) > 0.5).float()
    q_true = F.normalize(torch.randn(b, 4), dim=1); t_true = centre; model_pts = (torch.rand(b, 500, 3) - 0.5) * 0.1
    net = net.to(dev)
    rgb, pixels, points, origin, pitch, cls, occ, q_true, t_true, model_pts = (
        x.to(dev) for x in (rgb, pixels, points, origin, pitch, cls, occ, q_true, t_true, model_pts))
    print(f"PyTorch {torch.__version__} on {dev}, {sum(x.numel() for x in net.parameters())} parameters, batch {b}, crop {crop}, {pts} points")
    inputs = (rgb, pixels, points, origin, pitch, cls, occ)
    if a.flops:
        return count_flops(net, inputs, q_true, t_true, model_pts)
    net.eval(); times = []
    with torch.no_grad():
        for i in range(a.iters + 1):
            sync(); t0 = time.time(); net(*inputs); sync()
            if i: times.append(time.time() - t0)
    print(f"forward: median {sorted(times)[len(times)//2]:.3f} s, {memory()}")
    net.train(); opt = torch.optim.Adam(net.parameters(), 1e-4); fb = []
    for i in range(a.iters + 1):
        sync(); t0 = time.time(); loss = training_loss(net, inputs, q_true, t_true, model_pts)
        opt.zero_grad(); loss.backward(); sync()
        if i: fb.append(time.time() - t0)
        opt.step()
    print(f"forward + backward: median {sorted(fb)[len(fb)//2]:.3f} s, {memory()}")

if __name__ == "__main__":
    main()
