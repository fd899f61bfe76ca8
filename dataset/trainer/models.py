"""Grasp networks: a torchvision backbone whose last layer outputs n grasp log-worths.

The study used GoogLeNet, Inception-v3 and ResNet-50, ImageNet-initialised, with the
1000-way classifier replaced. ``resnet18`` and ``mobilenet_v3_small`` are there for CPUs,
``tiny`` (a 4-layer CNN) for tests and demos that must train in seconds.

Heads:
* ``logworth`` (default): the linear outputs are the PL log-worths ``s``; P(grasp first)
  = softmax(s). Unconstrained, so the PL likelihood can be fitted exactly.
* ``sigmoid``: the paper's form, worth = sigmoid(x) in (0, 1), so s = log sigmoid(x)
  (computed as ``logsigmoid`` for stability). Only for replication: it caps how much
  one grasp can dominate another when the others' x are large.

Weights: ``none`` (random init), ``imagenet`` (torchvision's weights enum; downloaded
into the torch hub cache on first use, so it needs internet once), or a path to a
local file: a torchvision state dict of the same architecture, or a graspkit
checkpoint (fine-tune a previous run).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .config import BACKBONES, HEADS
from .run_files import CHECKPOINT_FORMAT, load_checkpoint_file

#: smallest input each backbone accepts (Inception-v3's stride pattern needs 75 px)
MIN_SIZE = {"inception_v3": 75, "googlenet": 32}


class TinyCNN(nn.Module):
    """Five conv blocks and a linear layer: ~100 k parameters, trains in seconds on a CPU.

    GroupNorm, not BatchNorm: each image is normalised on its own, so the outputs do not
    depend on how a batch is split across DDP ranks (the tests compare 2 ranks with 1).
    """

    def __init__(self, n_out: int = 1000, width: int = 32) -> None:
        super().__init__()
        # five stride-2 blocks: a 63 px receptive field, enough to see a whole object's
        # outline at 64-128 px (four blocks see only 31 px: texture, not shape)
        chans = [3, width // 2, width, width * 2, width * 2, width * 2]
        layers: list[nn.Module] = []
        for a, b in zip(chans[:-1], chans[1:], strict=True):
            layers += [nn.Conv2d(a, b, 3, stride=2, padding=1, bias=False), nn.GroupNorm(4, b), nn.ReLU(inplace=True)]
        self.features = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.fc = nn.Linear(chans[-1], n_out)

    def forward(self, x):
        return self.fc(self.features(x))


def _torchvision(backbone: str, imagenet: bool) -> nn.Module:
    import torchvision.models as tvm

    if backbone == "tiny":
        if imagenet:
            raise ValueError("the tiny CNN has no ImageNet weights; use --weights none")
        return TinyCNN()
    builders = {
        "googlenet": (tvm.googlenet, tvm.GoogLeNet_Weights),
        "inception_v3": (tvm.inception_v3, tvm.Inception_V3_Weights),
        "resnet50": (tvm.resnet50, tvm.ResNet50_Weights),
        "resnet18": (tvm.resnet18, tvm.ResNet18_Weights),
        "mobilenet_v3_small": (tvm.mobilenet_v3_small, tvm.MobileNet_V3_Small_Weights),
    }
    fn, enum = builders[backbone]
    kwargs = {}
    if backbone in ("googlenet", "inception_v3"):
        kwargs = {"aux_logits": False} if imagenet else {"aux_logits": False, "init_weights": True}
    if imagenet:
        try:
            return fn(weights=enum.DEFAULT, **kwargs)
        except Exception as exc:  # URLError, HTTPError, hash mismatch ...
            raise ValueError(
                f"could not get torchvision's ImageNet weights for {backbone} ({exc}); they are "
                f"downloaded on first use, so this needs internet once. Offline: download "
                f"{enum.DEFAULT.url} elsewhere and pass --weights PATH"
            ) from None
    return fn(weights=None, **kwargs)


def _last_linear(model: nn.Module) -> tuple[nn.Module, str]:
    """(parent module, attribute) of the classifier's final Linear layer."""
    if isinstance(getattr(model, "fc", None), nn.Linear):
        return model, "fc"
    cls = getattr(model, "classifier", None)
    if isinstance(cls, nn.Sequential) and isinstance(cls[-1], nn.Linear):
        return cls, str(len(cls) - 1)
    raise TypeError(f"do not know the last layer of {type(model).__name__}")


def _load_backbone_state(model: nn.Module, obj, path: Path) -> None:
    """Load a torchvision-format state dict; the 1000-way classifier may differ in shape."""
    state = obj.get("state_dict", obj) if isinstance(obj, dict) else None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{path} is not a state dict of tensors (torch.save(model.state_dict(), path))")
    own = model.state_dict()
    usable = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
    missing = [k for k in own if k not in usable and not k.startswith(("fc.", "classifier."))]
    if missing:
        raise ValueError(
            f"{path} does not fit this backbone: {len(missing)} weight(s) missing or of another "
            f"shape, e.g. {missing[:3]}; was it saved from another architecture?"
        )
    model.load_state_dict(usable, strict=False)


class GraspNet(nn.Module):
    """Backbone + n outputs -> PL log-worths (B, n)."""

    def __init__(self, backbone: str, n: int, head: str = "logworth", weights: str = "none") -> None:
        super().__init__()
        if backbone not in BACKBONES:
            raise ValueError(f"unknown backbone {backbone!r}; choose one of {', '.join(BACKBONES)}")
        if head not in HEADS:
            raise ValueError(f"unknown head {head!r}; choose 'logworth' or 'sigmoid'")
        if n < 2:
            raise ValueError(f"a grasp model needs n >= 2 outputs, got {n}")
        weights = str(weights or "none")
        checkpoint_state = None
        imagenet = weights.lower() == "imagenet"
        net = _torchvision(backbone, imagenet)
        if weights.lower() not in ("none", "imagenet"):
            path = Path(weights)
            if not path.is_file():
                raise FileNotFoundError(
                    f"--weights {weights}: no such file; use 'none', 'imagenet' or a path to a "
                    f"state dict"
                )
            obj = load_checkpoint_file(path)
            if isinstance(obj, dict) and obj.get("format") == CHECKPOINT_FORMAT:
                checkpoint_state = obj["model"]
            else:
                _load_backbone_state(net, obj, path)
        parent, attr = _last_linear(net)
        old = getattr(parent, attr)
        setattr(parent, attr, nn.Linear(old.in_features, n))
        self.backbone = net
        self.backbone_name = backbone
        self.head = head
        self.n = n
        if checkpoint_state is not None:
            try:
                self.load_state_dict(checkpoint_state)
            except RuntimeError as exc:
                raise ValueError(f"--weights {weights}: checkpoint does not fit {backbone} with {n} "
                                 f"outputs ({str(exc).splitlines()[0]})") from None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.backbone(x)
        if not isinstance(out, torch.Tensor):  # torchvision namedtuple outputs
            out = out[0]
        out = out.float()  # the PL loss in float32 even under autocast
        if self.head == "sigmoid":
            return F.logsigmoid(out)
        return out


def build_model(backbone: str, n: int, head: str = "logworth", weights: str = "none") -> GraspNet:
    return GraspNet(backbone, n, head=head, weights=weights)


def check_image_size(backbone: str, image_size: int) -> None:
    need = MIN_SIZE.get(backbone, 16)
    if image_size < need:
        raise ValueError(f"{backbone} needs images of at least {need} px; got --image-size {image_size}")
