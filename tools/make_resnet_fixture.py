"""Writes model/tests/fixtures/resnet18_tiny.{pth,safetensors}: random weights under torchvision
resnet18's parameter names, at the widths of NetworkConfig::tiny() (8, 8, 16, 16), to test
loading ImageNet weights without shipping them.

    python tools/make_resnet_fixture.py
"""
import torch
from safetensors.torch import save_file

torch.manual_seed(0)
w = [8, 8, 16, 16]
sd = {}
def bn(name, c):
    sd[name + ".weight"] = torch.rand(c) + 0.5; sd[name + ".bias"] = torch.randn(c) * 0.1
    sd[name + ".running_mean"] = torch.randn(c) * 0.1; sd[name + ".running_var"] = torch.rand(c) + 0.5
    sd[name + ".num_batches_tracked"] = torch.tensor(100)
sd["conv1.weight"] = torch.randn(w[0], 3, 7, 7) * 0.1; bn("bn1", w[0])
cin = w[0]
for li, (cout, stride) in enumerate(zip(w, [1, 2, 1, 1]), start=1):
    for bi in range(2):
        s = stride if bi == 0 else 1; ci = cin if bi == 0 else cout; p = f"layer{li}.{bi}"
        sd[p + ".conv1.weight"] = torch.randn(cout, ci, 3, 3) * 0.1; bn(p + ".bn1", cout)
        sd[p + ".conv2.weight"] = torch.randn(cout, cout, 3, 3) * 0.1; bn(p + ".bn2", cout)
        if bi == 0 and (ci != cout or s != 1):
            sd[p + ".downsample.0.weight"] = torch.randn(cout, ci, 1, 1) * 0.1; bn(p + ".downsample.1", cout)
    cin = cout
sd["fc.weight"] = torch.randn(1000, w[3]); sd["fc.bias"] = torch.zeros(1000)
torch.save(sd, "model/tests/fixtures/resnet18_tiny.pth")
save_file({k: v.contiguous() for k, v in sd.items()}, "model/tests/fixtures/resnet18_tiny.safetensors")
print(len(sd), "tensors; conv1.weight[0,0,0,:3] =", sd["conv1.weight"][0, 0, 0, :3].tolist(), "bn1.weight[:2] =", sd["bn1.weight"][:2].tolist())

# Reference output of the dilated trunk (eval-mode batch norm) on a fixed input, for the test.
import json
import torch.nn.functional as F
def bnf(x, n): return F.batch_norm(x, sd[n + ".running_mean"], sd[n + ".running_var"], sd[n + ".weight"], sd[n + ".bias"], False, 0.0, 1e-5)
x = (torch.arange(2 * 3 * 32 * 32, dtype=torch.float32).reshape(2, 3, 32, 32) % 17) / 8.0 - 1.0
y = F.max_pool2d(F.relu(bnf(F.conv2d(x, sd["conv1.weight"], stride=2, padding=3), "bn1")), 3, 2, 1)
for li, stride, dil in [(1, 1, 1), (2, 2, 1), (3, 1, 2), (4, 1, 4)]:
    for bi in range(2):
        p = f"layer{li}.{bi}"; s = stride if bi == 0 else 1; d = 1 if bi == 0 else dil
        h = F.relu(bnf(F.conv2d(y, sd[p + ".conv1.weight"], stride=s, padding=d, dilation=d), p + ".bn1"))
        h = bnf(F.conv2d(h, sd[p + ".conv2.weight"], padding=d, dilation=d), p + ".bn2")
        idn = bnf(F.conv2d(y, sd[p + ".downsample.0.weight"], stride=s), p + ".downsample.1") if p + ".downsample.0.weight" in sd else y
        y = F.relu(h + idn)
json.dump({"shape": list(y.shape), "values": y.flatten().tolist()}, open("model/tests/fixtures/resnet18_tiny_output.json", "w"))
print("reference output", list(y.shape), float(y.sum()))
